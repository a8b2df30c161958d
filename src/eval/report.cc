#include "facemvs/eval/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "facemvs/core/file_util.h"

namespace facemvs {

std::string HtmlEscape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '&':
        out += "&amp;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

std::string FormatFixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

namespace {

double Number(const nlohmann::json& j, const char* key, double fallback = NAN) {
  return j.contains(key) && j[key].is_number() ? j[key].get<double>() : fallback;
}

// j[key], or an empty object when absent (never a temporary: items() keeps a reference).
const nlohmann::json& Member(const nlohmann::json& j, const char* key) {
  static const nlohmann::json empty = nlohmann::json::object();
  return j.contains(key) ? j[key] : empty;
}

std::string Seconds(double s) {
  if (s < 60) return FormatFixed(s, s < 10 ? 1 : 0) + " s";
  const int m = static_cast<int>(s / 60);
  return std::to_string(m) + " min " + std::to_string(static_cast<int>(s - 60 * m)) + " s";
}

// A measure shown with its label, unit and rounding.
struct Row {
  const char* key;
  const char* label;
  double factor;  // displayed = value * factor
  int digits;
};

void Rows(std::ostringstream& html, const nlohmann::json& section, const std::vector<Row>& rows) {
  html << "<table class=\"numbers\">\n";
  for (const Row& r : rows) {
    if (!section.contains(r.key)) continue;
    const auto& v = section[r.key];
    std::string text;
    if (v.is_number()) {
      text = FormatFixed(v.get<double>() * r.factor, r.digits);
    } else if (v.is_boolean()) {
      text = v.get<bool>() ? "yes" : "no";
    } else if (v.is_string()) {
      text = HtmlEscape(v.get<std::string>());
    } else {
      continue;
    }
    html << "<tr><th>" << r.label << "</th><td>" << text << "</td></tr>\n";
  }
  html << "</table>\n";
}

const std::vector<Row> kImageRows = {
    {"views", "Held-out views", 1, 0},
    {"psnr_mean", "PSNR over the evaluation masks, misses counted (dB)", 1, 2},
    {"ssim_mean", "SSIM over the evaluation masks", 1, 3},
    {"coverage_mean", "Evaluation masks covered by the mesh (%)", 100, 1},
    {"psnr_covered_mean", "PSNR on the covered pixels only (dB)", 1, 2},
    {"psnr_unmatched_mean", "PSNR without exposure matching (dB)", 1, 2},
    {"exposure_matched", "Exposure matched per photo and channel", 1, 0},
    {"mask", "Evaluation masks", 1, 0}};

const std::vector<Row> kGeometryRows = {
    {"region", "Region measured", 1, 0},
    {"accuracy_median_mm", "Accuracy, median distance mesh to reference (mm)", 1, 3},
    {"accuracy_mean_mm", "Accuracy, mean (mm)", 1, 3},
    {"completeness_median_mm", "Completeness, median distance reference to mesh (mm)", 1, 3},
    {"completeness_mean_mm", "Completeness, mean (mm)", 1, 3},
    {"precision_1mm", "Precision: mesh within 1 mm of the reference (%)", 100, 1},
    {"recall_1mm", "Recall: reference within 1 mm of the mesh (%)", 100, 1},
    {"fscore_1mm", "F-score at 1 mm (%)", 100, 1},
    {"reference_samples", "Reference samples", 1, 0},
    {"target_samples", "Mesh samples", 1, 0},
    {"sample_spacing_mm", "Sample spacing (mm)", 1, 2},
    {"outlier_mm", "Distances capped at (mm)", 1, 0},
    {"reference", "Reference mesh", 1, 0}};

const std::vector<Row> kPointRows = {{"fused", "Fused points", 1, 0},
                                     {"regularize_dropped", "Dropped by the 3DMM (outliers)", 1, 0},
                                     {"regularize_added", "Added by the 3DMM (holes)", 1, 0},
                                     {"regularized", "Points after regularization", 1, 0},
                                     {"mesh_faces", "Mesh triangles", 1, 0}};

const std::vector<Row> kFitRows = {{"scale", "Metric scale of the fitted model", 1, 4},
                                   {"scale_stddev", "Its standard deviation", 1, 4},
                                   {"face_width_mm", "Face width, jaw landmarks 0-16 (mm)", 1, 1},
                                   {"face_height_mm", "Face height, nasion to chin (mm)", 1, 1},
                                   {"landmark_rms_mm", "Landmark residual RMS (mm)", 1, 2},
                                   {"point_rms_mm", "Point residual RMS (mm)", 1, 3}};

// The summary at the top, in words.
void Summary(std::ostringstream& html, const nlohmann::json& r) {
  html << "<div class=\"summary\">\n";
  if (r.contains("capture")) {
    const auto& c = r["capture"];
    std::string formats;
    for (const auto& f : c.value("formats", nlohmann::json::array())) {
      formats += (formats.empty() ? "" : ", ") + f.get<std::string>();
    }
    if (c.contains("video")) {
      const auto& v = c["video"];
      const auto& info = Member(v, "video");
      html << "<p><b>Captured:</b> a " << FormatFixed(Number(info, "seconds", 0), 1) << " s video ("
           << info.value("width", 0) << " &times; " << info.value("height", 0) << " px, "
           << FormatFixed(Number(info, "fps", 0), 0) << " fps, " << v.value("decoded_frames", 0)
           << " frames): " << Member(v, "keyframes").size() << " keyframes taken, "
           << v.value("blurred_frames", 0) << " blurred frames not used (below).</p>\n<p>";
    } else {
      html << "<p><b>Captured:</b> " << c.value("photos", 0) << " photos";
    }
    if (!c.contains("video")) {
      if (c.contains("width")) html << " of " << c["width"] << " &times; " << c["height"] << " px";
      if (!formats.empty()) html << " (" << HtmlEscape(formats) << ")";
      html << ". ";
    }
    html << "<b>Cameras:</b> " << c.value("views_registered", 0) << " views registered";
    if (r.contains("pose_sources")) {
      const auto& s = r["pose_sources"];
      int colmap = 0, landmarks = 0, features = 0;
      for (const auto& [name, source] : Member(s, "views").items()) {
        const std::string v = source.is_string() ? source.get<std::string>() : "";
        colmap += v == "colmap";
        landmarks += v == "landmarks";
        features += v == "features";
      }
      html << " (" << colmap << " by COLMAP, " << landmarks << " from face landmarks, " << features
           << " from features";
      const int missing = static_cast<int>(s.value("unregistered", nlohmann::json::array()).size());
      if (missing > 0) html << "; " << missing << " not registered";
      const size_t left_out = Member(s, "left_out").size(), turned = Member(s, "turned_deg").size();
      const size_t copies = Member(s, "duplicates").size();
      if (copies > 0) {
        html << "; " << copies << " more the same photo as a registered one, which take its "
             << "camera (listed below)";
      }
      if (left_out > 0)
        html << "; " << left_out << " left out (duplicates or blurred, listed below)";
      if (turned > 0) html << "; " << turned << " stored turned, used upright";
      html << ")";
    } else if (c.value("cameras_from", "") == "import") {
      html << " (imported)";
    }
    html << ", " << c.value("views_held_out", 0) << " held out for evaluation.</p>\n";
  }
  if (r.contains("images")) {
    const auto& im = r["images"];
    html << "<p class=\"headline\"><b>Held-out views:</b> PSNR "
         << FormatFixed(Number(im, "psnr_mean"), 1) << " dB, SSIM "
         << FormatFixed(Number(im, "ssim_mean"), 3) << ", "
         << FormatFixed(100 * Number(im, "coverage_mean", 1), 1) << " % of the face covered ("
         << FormatFixed(Number(im, "psnr_covered_mean"), 1)
         << " dB on the covered pixels alone).</p>\n";
  }
  if (r.contains("geometry")) {
    const auto& g = r["geometry"];
    html << "<p><b>Against the reference mesh</b> (" << HtmlEscape(g.value("region", "all"))
         << "): accuracy median " << FormatFixed(Number(g, "accuracy_median_mm"), 3)
         << " mm, recall " << FormatFixed(100 * Number(g, "recall_1mm"), 1) << " % at 1 mm.</p>\n";
  }
  if (r.contains("fit")) {
    const auto& f = r["fit"];
    html << "<p><b>Face:</b> ";
    if (f.contains("face_width_mm")) {
      html << FormatFixed(Number(f, "face_width_mm"), 0) << " mm wide, "
           << FormatFixed(Number(f, "face_height_mm"), 0)
           << " mm from nasion to chin (metric, from the "
           << "fitted 3D Morphable Model); ";
    }
    html << "model scale " << FormatFixed(Number(f, "scale"), 3) << " &plusmn; "
         << FormatFixed(Number(f, "scale_stddev"), 3) << ".</p>\n";
  }
  if (r.contains("seconds_total")) {
    html << "<p><b>Time:</b> " << Seconds(Number(r, "seconds_total"))
         << " for the stages that ran.</p>\n";
  }
  html << "</div>\n";
}

// The video's frames over time: sharpness against its neighbours (grey; red where blurred),
// the viewpoint along the walk (blue line), and the keyframes taken (green ticks).
void FramesSection(std::ostringstream& html, const nlohmann::json& v) {
  const auto& per = Member(v, "per_frame");
  const auto& t = Member(per, "time_s");
  if (t.empty()) return;
  const auto& sharp = Member(per, "relative_sharpness");
  const auto& blurred = Member(per, "blurred");
  const auto& view = Member(per, "viewpoint");
  const int w = 720, h = 220, left = 40, bottom = 36, top_pad = 10;
  const double t_end = std::max(1e-6, t.back().get<double>());
  double v_max = 1e-6;
  for (const auto& x : view) v_max = std::max(v_max, x.get<double>());
  const auto X = [&](double time) { return left + (w - left - 10) * time / t_end; };
  const auto Y = [&](double frac) { return h - bottom - (h - bottom - top_pad) * frac; };
  html << "<h2>Frames from the video</h2>\n<p class=\"hint\">Every frame's sharpness (weakest "
          "direction of detail, against the median of the frames around it: grey bars, red where "
          "blurred and not used; full height = 2&times;), the viewpoint along the walk (blue, "
       << HtmlEscape(v.value("viewpoint_units", "")) << ") and the keyframes taken (green).</p>\n";
  html << "<figure class=\"plot\"><svg width=\"" << w << "\" height=\"" << h
       << "\" role=\"img\">\n";
  for (int s = 0; s <= static_cast<int>(t_end); s += std::max(1, static_cast<int>(t_end / 10))) {
    html << "<text x=\"" << X(s) << "\" y=\"" << h - bottom + 14
         << "\" text-anchor=\"middle\" font-size=\"10\">" << s << " s</text>\n";
  }
  const double bar = std::max(1.0, (w - left - 10.0) / t.size());
  for (size_t i = 0; i < t.size() && i < sharp.size(); ++i) {
    const double frac = std::min(1.0, sharp[i].get<double>() / 2);
    const bool b = i < blurred.size() && blurred[i].get<int>() != 0;
    html << "<rect x=\"" << X(t[i].get<double>()) << "\" y=\"" << Y(frac) << "\" width=\"" << bar
         << "\" height=\"" << Y(0) - Y(frac) << "\" fill=\"" << (b ? "#d9534f" : "#bbb") << "\"/>";
  }
  html << "\n<polyline fill=\"none\" stroke=\"#3b7dd8\" stroke-width=\"1.5\" points=\"";
  for (size_t i = 0; i < t.size() && i < view.size(); ++i) {
    html << X(t[i].get<double>()) << "," << Y(view[i].get<double>() / v_max) << " ";
  }
  html << "\"/>\n";
  for (const auto& k : Member(v, "keyframes")) {
    const double x = X(Number(k, "time_s", 0));
    html << "<line x1=\"" << x << "\" x2=\"" << x << "\" y1=\"" << Y(0) << "\" y2=\"" << Y(1)
         << "\" stroke=\"#2a9d3a\" stroke-width=\"1\" opacity=\"0.7\"><title>"
         << HtmlEscape(k.value("name", "")) << "</title></line>";
  }
  html << "\n</svg><figcaption>The video's frames over time</figcaption></figure>\n";
  if (!Member(v, "notes").empty()) {
    html << "<ul>";
    for (const auto& n : v["notes"]) html << "<li>" << HtmlEscape(n.get<std::string>()) << "</li>";
    html << "</ul>\n";
  }
  html << "<table><tr><th>Keyframe</th><th>Time (s)</th><th>Sharpness vs its neighbours</th>"
          "<th>Why</th></tr>\n";
  for (const auto& k : Member(v, "keyframes")) {
    html << "<tr><td>" << HtmlEscape(k.value("name", "")) << "</td><td>"
         << FormatFixed(Number(k, "time_s", 0), 2) << "</td><td>"
         << FormatFixed(Number(k, "sharpness_vs_neighbourhood", 0), 2) << "&times;</td><td>"
         << HtmlEscape(k.value("why", "")) << "</td></tr>\n";
  }
  html << "</table>\n";
}

// Bars of per-view PSNR (dB) with coverage as a second, thin bar.
void PsnrPlot(std::ostringstream& html, const nlohmann::json& views) {
  if (views.empty()) return;
  const int n = static_cast<int>(views.size()), w = 640, h = 220, left = 40, bottom = 40;
  double top = 10;
  for (const auto& v : views) top = std::max(top, Number(v, "psnr", 0));
  top = 10 * std::ceil(top / 10);
  const double bw = double(w - left - 10) / n;
  html << "<figure class=\"plot\"><svg width=\"" << w << "\" height=\"" << h
       << "\" role=\"img\">\n";
  for (int t = 0; t <= top; t += 10) {
    const double y = h - bottom - (h - bottom - 10) * t / top;
    html << "<line x1=\"" << left << "\" x2=\"" << w - 10 << "\" y1=\"" << y << "\" y2=\"" << y
         << "\" stroke=\"#ddd\"/><text x=\"" << left - 5 << "\" y=\"" << y + 4
         << "\" text-anchor=\"end\" font-size=\"11\">" << t << "</text>\n";
  }
  for (int i = 0; i < n; ++i) {
    const auto& v = views[i];
    const double p = Number(v, "psnr", 0), cov = Number(v, "coverage", 0);
    const double x = left + i * bw + 0.15 * bw;
    const double bh = (h - bottom - 10) * p / top;
    html << "<rect x=\"" << x << "\" y=\"" << h - bottom - bh << "\" width=\"" << 0.55 * bw
         << "\" height=\"" << bh << "\" fill=\"#3b7dd8\"><title>" << HtmlEscape(v.value("name", ""))
         << ": " << FormatFixed(p, 2) << " dB</title></rect>\n";
    const double ch = (h - bottom - 10) * cov;
    html << "<rect x=\"" << x + 0.6 * bw << "\" y=\"" << h - bottom - ch << "\" width=\""
         << 0.15 * bw << "\" height=\"" << ch << "\" fill=\"#e08a2c\"><title>coverage "
         << FormatFixed(100 * cov, 1) << " %</title></rect>\n";
    html << "<text x=\"" << x + 0.35 * bw << "\" y=\"" << h - bottom + 14
         << "\" text-anchor=\"middle\" font-size=\"10\">" << HtmlEscape(v.value("name", ""))
         << "</text>\n";
  }
  html << "</svg><figcaption>PSNR of each held-out view (blue, dB) and the share of its mask "
          "the mesh covers (orange, full height = 100 %)</figcaption></figure>\n";
}

void HistogramPlot(std::ostringstream& html, const nlohmann::json& histogram) {
  const auto& counts = histogram["counts"];
  if (counts.empty()) return;
  const double bin = histogram.value("bin_mm", 0.1);
  const int n = static_cast<int>(counts.size()), w = 640, h = 200, left = 50, bottom = 36;
  double total = 0, peak = 1;
  for (const auto& c : counts) {
    total += c.get<double>();
    peak = std::max(peak, c.get<double>());
  }
  const double bw = double(w - left - 10) / n;
  html << "<figure class=\"plot\"><svg width=\"" << w << "\" height=\"" << h
       << "\" role=\"img\">\n";
  for (int i = 0; i < n; ++i) {
    const double c = counts[i].get<double>();
    const double bh = (h - bottom - 10) * c / peak;
    const double x = left + i * bw;
    html << "<rect x=\"" << x + 1 << "\" y=\"" << h - bottom - bh << "\" width=\"" << bw - 2
         << "\" height=\"" << bh << "\" fill=\"" << (i + 1 == n ? "#c0392b" : "#5a9e5a")
         << "\"><title>" << FormatFixed(100 * c / std::max(1.0, total), 1) << " %</title></rect>\n";
    if (i % 5 == 0) {
      html << "<text x=\"" << x << "\" y=\"" << h - bottom + 14 << "\" font-size=\"11\">"
           << FormatFixed(i * bin, 1) << "</text>\n";
    }
  }
  html << "<text x=\"" << w - 10 << "\" y=\"" << h - bottom + 14
       << "\" text-anchor=\"end\" font-size=\"11\">&ge; " << FormatFixed((n - 1) * bin, 1)
       << " mm</text>\n</svg><figcaption>Distance of the mesh's vertices to the reference, in "
       << FormatFixed(bin, 1) << " mm bins (red: farther)</figcaption></figure>\n";
}

void LayoutPlot(std::ostringstream& html, const nlohmann::json& layout) {
  const auto& views = layout["views"];
  if (views.empty()) return;
  double extent = 1e-9;
  for (const auto& v : views) {
    extent = std::max({extent, std::abs(Number(v, "u", 0)), std::abs(Number(v, "v", 0))});
  }
  const int size = 360;
  const double scale = 0.42 * size / extent, c = size / 2.0;
  html << "<figure class=\"plot\"><svg width=\"" << size << "\" height=\"" << size
       << "\" role=\"img\">\n<circle cx=\"" << c << "\" cy=\"" << c
       << "\" r=\"3\" fill=\"#888\"/>\n";
  for (const auto& v : views) {
    const double x = c + scale * Number(v, "u", 0), y = c - scale * Number(v, "v", 0);
    const double dx = 18 * Number(v, "du", 0), dy = -18 * Number(v, "dv", 0);
    const bool held = v.value("held_out", false);
    const std::string color = held ? "#e08a2c" : "#3b7dd8";
    html << "<line x1=\"" << x << "\" y1=\"" << y << "\" x2=\"" << x + dx << "\" y2=\"" << y + dy
         << "\" stroke=\"" << color << "\"/><circle cx=\"" << x << "\" cy=\"" << y
         << "\" r=\"4\" fill=\"" << color << "\"><title>" << HtmlEscape(v.value("name", ""))
         << (held ? " (held out)" : "") << "</title></circle>\n";
  }
  html << "</svg><figcaption>Cameras seen from above (along the axis their centres vary "
          "least), with their viewing directions: blue reconstructs, orange is held out"
          "</figcaption></figure>\n";
}

void Viewer(std::ostringstream& html, const nlohmann::json& v) {
  html << "<h2>The textured mesh in 3D</h2>\n<div id=\"viewer\"><canvas id=\"view3d\" width=\"720\""
       << " height=\"" << static_cast<int>(720 / v.value("aspect", 4.0 / 3)) << "\"></canvas>";
  if (v.contains("still")) {
    html << "<img id=\"still\" src=\"" << HtmlEscape(v["still"].get<std::string>())
         << "\" alt=\"a render of the mesh\" hidden>";
  }
  html << "</div>\n<p class=\"hint\">Drag to turn, scroll to zoom, right-drag to pan. "
          "<span id=\"view3d-check\">3d view: not drawn</span></p>\n";
  for (const auto& s : v.value("scripts", nlohmann::json::array())) {
    html << "<script src=\"" << HtmlEscape(s.get<std::string>()) << "\"></script>\n";
  }
  html << "<script>var FACEMVS_VIEW = " << v.dump() << ";</script>\n";
  html << R"JS(<script>
(function () {
  var check = document.getElementById('view3d-check');
  var canvas = document.getElementById('view3d');
  var still = document.getElementById('still');
  function fallback(why) {
    canvas.hidden = true;
    if (still) still.hidden = false;
    check.textContent = '3d view: a still image (' + why + ')';
  }
  var gl = null;
  try { gl = canvas.getContext('webgl', {preserveDrawingBuffer: true, antialias: true}); } catch (e) {}
  if (!gl) return fallback('no WebGL in this browser');
  if (!window.THREE || !THREE.GLTFLoader || !window.FACEMVS_GLB) return fallback('three.js missing');
  var renderer = new THREE.WebGLRenderer({canvas: canvas, context: gl, preserveDrawingBuffer: true});
  renderer.setClearColor(0xffffff, 1);
  // The texture holds sRGB photo colours: show them as the photos do.
  if ('outputEncoding' in renderer) renderer.outputEncoding = THREE.sRGBEncoding;
  else renderer.gammaOutput = true;
  var scene = new THREE.Scene();
  var v = FACEMVS_VIEW;
  var camera = new THREE.PerspectiveCamera(v.fov_deg || 40, canvas.width / canvas.height, 0.001, 100);
  var bytes = atob(FACEMVS_GLB), buffer = new Uint8Array(bytes.length);
  for (var i = 0; i < bytes.length; ++i) buffer[i] = bytes.charCodeAt(i);
  new THREE.GLTFLoader().parse(buffer.buffer, '', function (gltf) {
    scene.add(gltf.scene);
    var box = new THREE.Box3().setFromObject(gltf.scene);
    var centre = box.getCenter(new THREE.Vector3());
    if (v.eye) {
      camera.position.fromArray(v.eye);
      camera.up.fromArray(v.up);
      centre.fromArray(v.target);
    } else {
      camera.position.copy(centre).add(new THREE.Vector3(0, 0, 3 * box.getSize(new THREE.Vector3()).length()));
    }
    camera.lookAt(centre);
    var controls = new THREE.OrbitControls(camera, canvas);
    controls.target.copy(centre);
    controls.update();
    function draw() { renderer.render(scene, camera); }
    controls.addEventListener('change', draw);
    draw();
    var w = gl.drawingBufferWidth, h = gl.drawingBufferHeight, px = new Uint8Array(4 * w * h);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
    var drawn = 0;
    for (var k = 0; k < px.length; k += 4) {
      if (px[k] < 250 || px[k + 1] < 250 || px[k + 2] < 250) ++drawn;
    }
    check.textContent = drawn > 0 ? '3d view: drawn, ' + drawn + ' of ' + (w * h) + ' pixels'
                                  : '3d view: blank';
  }, function (e) { console.error('glb: ' + e); fallback('the mesh did not load'); });
})();
</script>
)JS";
}

}  // namespace

std::string ReportHtml(const nlohmann::json& report) {
  std::ostringstream html;
  // Errors are counted from the first line, for readers and for the headless-browser test.
  html << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
       << "<title>facemvs report</title>\n<script>window.facemvsErrors = [];"
       << "window.addEventListener('error', function (e) { facemvsErrors.push(String(e.message "
       << "|| e.type)); }, true);(function () { var ce = console.error; console.error = "
       << "function () { facemvsErrors.push(Array.prototype.join.call(arguments, ' ')); "
       << "ce.apply(console, arguments); }; })();</script>\n"
       << "<style>body{font-family:system-ui,sans-serif;margin:2em auto;max-width:76em;"
       << "padding:0 1em;color:#222}h1{margin-bottom:0.2em}h2{margin-top:1.6em;border-bottom:"
       << "1px solid #ddd}.summary{background:#f4f7fb;border:1px solid #d5e0ee;padding:0.6em 1em;"
       << "border-radius:6px}.headline{font-size:1.15em}table{border-collapse:collapse;"
       << "margin:0.6em 0}th,td{border:1px solid #ddd;padding:0.25em 0.7em;text-align:left}"
       << "th{background:#f6f6f6;font-weight:normal}td{font-variant-numeric:tabular-nums}"
       << ".views{display:grid;grid-template-columns:repeat(3,1fr);gap:0.5em;margin:0.4em 0 1em}"
       << ".views img{width:100%;border:1px solid #ccc}.views figcaption{font-size:0.85em;"
       << "color:#555}figure{margin:0}figure.plot,figure.fig{display:inline-block;"
       << "margin:0.5em 1em 0.5em 0;vertical-align:top}figure.fig img{max-width:28em}"
       << "#view3d{border:1px solid #ccc;max-width:100%;cursor:grab}#still{max-width:720px}"
       << ".hint,.checks{font-size:0.85em;color:#666}</style></head><body>\n"
       << "<h1>facemvs report</h1>\n";
  Summary(html, report);
  if (report.contains("viewer")) Viewer(html, report["viewer"]);
  if (report.contains("held_out_views") && !report["held_out_views"].empty()) {
    html << "<h2>Held-out views: photo, render, error</h2>\n<p class=\"hint\">Each photo was "
            "kept out of the reconstruction; the render shows the textured mesh from its camera; "
            "the error map is |photo &minus; render| &times; 4 over the evaluation mask (bright: "
            "large; the mask's pixels the mesh misses count against black), grey outside it.</p>\n";
    for (const auto& v : report["held_out_views"]) {
      const std::string name = HtmlEscape(v.value("name", ""));
      html << "<h3>" << name;
      if (v.contains("psnr")) {
        html << ": PSNR " << FormatFixed(Number(v, "psnr"), 1) << " dB, SSIM "
             << FormatFixed(Number(v, "ssim"), 3) << ", "
             << FormatFixed(100 * Number(v, "coverage", 1), 1) << " % of the mask covered";
      }
      html << "</h3>\n<div class=\"views\">";
      for (const auto& [key, caption] : std::vector<std::pair<std::string, std::string>>{
               {"photo", "held-out photo"},
               {"render", "render of the mesh (Embree)"},
               {"error", "error map"}}) {
        html << "<figure><img src=\"" << HtmlEscape(v.value(key, "")) << "\" alt=\"" << caption
             << " " << name << "\"><figcaption>" << caption << "</figcaption></figure>";
      }
      html << "</div>\n";
    }
  }
  if (report.contains("capture") && report["capture"].contains("video")) {
    FramesSection(html, report["capture"]["video"]);
  }
  const bool plots = (report.contains("images") && report["images"].contains("per_view")) ||
                     (report.contains("geometry") && report["geometry"].contains("histogram")) ||
                     report.contains("camera_layout");
  if (plots) {
    html << "<h2>Plots</h2>\n";
    if (report.contains("images") && report["images"].contains("per_view")) {
      PsnrPlot(html, report["images"]["per_view"]);
    }
    if (report.contains("geometry") && report["geometry"].contains("histogram")) {
      HistogramPlot(html, report["geometry"]["histogram"]);
    }
    if (report.contains("camera_layout")) LayoutPlot(html, report["camera_layout"]);
  }
  html << "<h2>Figures</h2>\n";
  if (report.contains("images")) {
    html << "<h3>Held-out views</h3>\n";
    Rows(html, report["images"], kImageRows);
    if (report["images"].contains("per_view")) {
      html << "<table><tr><th>View</th><th>PSNR (dB)</th><th>SSIM</th><th>Mask covered (%)</th>"
           << "<th>PSNR covered only (dB)</th></tr>\n";
      for (const auto& v : report["images"]["per_view"]) {
        html << "<tr><td>" << HtmlEscape(v.value("name", "")) << "</td><td>"
             << FormatFixed(Number(v, "psnr"), 2) << "</td><td>"
             << FormatFixed(Number(v, "ssim"), 3) << "</td><td>"
             << FormatFixed(100 * Number(v, "coverage", 1), 1) << "</td><td>"
             << FormatFixed(Number(v, "psnr_covered"), 2) << "</td></tr>\n";
      }
      html << "</table>\n";
    }
  }
  if (report.contains("geometry")) {
    html << "<h3>Geometry against the reference</h3>\n";
    Rows(html, report["geometry"], kGeometryRows);
  }
  if (report.contains("fit")) {
    html << "<h3>The fitted 3D Morphable Model</h3>\n";
    Rows(html, report["fit"], kFitRows);
  }
  if (report.contains("points")) {
    html << "<h3>Points and mesh</h3>\n";
    Rows(html, report["points"], kPointRows);
  }
  if (report.contains("pose_sources")) {
    const auto& sources = report["pose_sources"];
    html << "<h3>Where the camera poses came "
            "from</h3>\n<table><tr><th>View</th><th>Source</th></tr>\n";
    for (const auto& [name, source] : Member(sources, "views").items()) {
      html << "<tr><td>" << HtmlEscape(name) << "</td><td>"
           << HtmlEscape(source.is_string() ? source.get<std::string>() : source.dump())
           << "</td></tr>\n";
    }
    // Why each photo has no pose (older workspaces recorded only the misplaced ones').
    nlohmann::json whys = Member(sources, "why_unregistered");
    if (whys.empty()) whys = Member(sources, "misplaced");
    for (const auto& u : sources.value("unregistered", nlohmann::json::array())) {
      const std::string name = u.is_string() ? u.get<std::string>() : u.dump();
      const auto why = whys.find(name);
      html << "<tr><td>" << HtmlEscape(name) << "</td><td>not registered"
           << (why != whys.end() && why->is_string() ? ": " + HtmlEscape(why->get<std::string>())
                                                     : std::string())
           << "</td></tr>\n";
    }
    for (const auto& [name, twin] : Member(sources, "duplicates").items()) {
      html << "<tr><td>" << HtmlEscape(name) << "</td><td>the same photo as "
           << HtmlEscape(twin.is_string() ? twin.get<std::string>() : twin.dump())
           << ": its camera</td></tr>\n";
    }
    for (const auto& [name, why] : Member(sources, "left_out").items()) {
      html << "<tr><td>" << HtmlEscape(name) << "</td><td>left out: "
           << HtmlEscape(why.is_string() ? why.get<std::string>() : why.dump()) << "</td></tr>\n";
    }
    for (const auto& [name, deg] : Member(sources, "turned_deg").items()) {
      html << "<tr><td>" << HtmlEscape(name) << "</td><td>stored turned; used turned " << deg.dump()
           << " degrees clockwise</td></tr>\n";
    }
    html << "</table>\n";
  }
  if (report.contains("stages")) {
    html << "<h3>Stages</h3>\n<table><tr><th>Stage</th><th>Status</th><th>Time</th></tr>\n";
    for (const auto& st : report["stages"]) {
      html << "<tr><td>" << HtmlEscape(st.value("name", "")) << "</td><td>"
           << HtmlEscape(st.value("status", "")) << "</td><td>" << Seconds(st.value("seconds", 0.0))
           << "</td></tr>\n";
    }
    html << "</table>\n";
  }
  if (report.contains("figures") && !report["figures"].empty()) {
    html << "<h3>Depth, confidence, landmarks, texture</h3>\n";
    for (const auto& f : report["figures"]) {
      html << "<figure class=\"fig\"><img src=\"" << HtmlEscape(f.value("path", "")) << "\" alt=\""
           << HtmlEscape(f.value("title", "")) << "\"><figcaption>"
           << HtmlEscape(f.value("title", "")) << "</figcaption></figure>\n";
    }
  }
  if (report.contains("note")) {
    html << "<p class=\"hint\">" << HtmlEscape(report["note"].get<std::string>()) << "</p>\n";
  }
  // For readers and for the headless-browser test: what loaded and what went wrong.
  html << "<p class=\"checks\"><span id=\"image-check\">images: not checked</span>; "
       << "<span id=\"error-check\">page errors: not checked</span></p>\n"
       << "<script>window.addEventListener('load',function(){var im=document.images,ok=0,n=0;"
       << "for(var k=0;k<im.length;k++){if(im[k].id==='still')continue;++n;"
       << "if(im[k].complete&&im[k].naturalWidth>0)ok++;}"
       << "document.getElementById('image-check').textContent='images: '+ok+' of '+n+"
       << "' loaded';setTimeout(function(){document.getElementById('error-check').textContent="
       << "'page errors: '+facemvsErrors.length+(facemvsErrors.length?' ('+facemvsErrors.join("
       << "'; ')+')':'');},0);});</script>\n";
  if (report.contains("attribution")) {
    html << "<p class=\"hint\">" << HtmlEscape(report["attribution"].get<std::string>())
         << "</p>\n";
  }
  html << "</body></html>\n";
  return html.str();
}

void WriteReport(const nlohmann::json& report, const std::string& json_path,
                 const std::string& html_path) {
  WriteFileAtomic(json_path, report.dump(2) + "\n");
  if (!html_path.empty()) WriteFileAtomic(html_path, ReportHtml(report));
}

}  // namespace facemvs
