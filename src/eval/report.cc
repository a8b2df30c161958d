#include "facemvs/eval/report.h"

#include <sstream>

#include "facemvs/core/file_util.h"

namespace facemvs {
namespace {

std::string Escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '&': out += "&amp;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string Cell(const nlohmann::json& v) {
  if (v.is_number_float()) {
    std::ostringstream s;
    s.precision(4);
    s << std::fixed << v.get<double>();
    return s.str();
  }
  if (v.is_string()) return Escape(v.get<std::string>());
  return Escape(v.dump());
}

void Table(std::ostringstream& html, const nlohmann::json& section) {
  html << "<table>\n";
  for (const auto& [key, value] : section.items()) {
    if (value.is_array() || value.is_object()) continue;
    html << "<tr><th>" << Escape(key) << "</th><td>" << Cell(value) << "</td></tr>\n";
  }
  html << "</table>\n";
}

}  // namespace

std::string ReportHtml(const nlohmann::json& report) {
  std::ostringstream html;
  html << "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>facemvs report</title>\n"
       << "<style>body{font-family:sans-serif;margin:2em;max-width:70em}"
       << "table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;"
       << "padding:0.3em 0.8em;text-align:left}th{background:#f3f3f3}"
       << "figure{display:inline-block;margin:0.5em}img{max-width:30em}</style></head><body>\n"
       << "<h1>facemvs report</h1>\n";
  if (report.contains("images")) {
    const auto& images = report["images"];
    html << "<h2>Images</h2>\n";
    Table(html, images);
    if (images.contains("per_view")) {
      html << "<table><tr><th>view</th><th>PSNR (dB)</th><th>SSIM</th></tr>\n";
      for (const auto& v : images["per_view"]) {
        html << "<tr><td>" << Cell(v.value("name", "")) << "</td><td>" << Cell(v["psnr"])
             << "</td><td>" << Cell(v["ssim"]) << "</td></tr>\n";
      }
      html << "</table>\n";
    }
  }
  if (report.contains("geometry")) {
    html << "<h2>Geometry</h2>\n";
    Table(html, report["geometry"]);
  }
  if (report.contains("cameras")) {
    html << "<h2>Cameras</h2>\n";
    Table(html, report["cameras"]);
  }
  if (report.contains("pose_sources")) {
    // Which photos COLMAP posed and which the face-aware recovery did.
    const auto& sources = report["pose_sources"];
    html << "<h2>Where the camera poses came from</h2>\n";
    Table(html, sources);
    if (sources.contains("views")) {
      html << "<table>\n";
      for (const auto& [name, source] : sources["views"].items()) {
        html << "<tr><th>" << Escape(name) << "</th><td>" << Cell(source) << "</td></tr>\n";
      }
      html << "</table>\n";
    }
  }
  if (report.contains("points")) {
    html << "<h2>Points</h2>\n";
    Table(html, report["points"]);
  }
  if (report.contains("stages")) {
    html << "<h2>Stages</h2>\n<table><tr><th>stage</th><th>status</th><th>seconds</th></tr>\n";
    for (const auto& st : report["stages"]) {
      html << "<tr><td>" << Cell(st.value("name", "")) << "</td><td>" << Cell(st.value("status", ""))
           << "</td><td>" << Cell(st.value("seconds", 0.0)) << "</td></tr>\n";
    }
    html << "</table>\n";
  }
  if (report.contains("note")) {
    html << "<p>" << Escape(report["note"].get<std::string>()) << "</p>\n";
  }
  if (report.contains("figures")) {
    html << "<h2>Figures</h2>\n";
    for (const auto& f : report["figures"]) {
      html << "<figure><img src=\"" << Escape(f.value("path", "")) << "\" alt=\""
           << Escape(f.value("title", "")) << "\"><figcaption>" << Escape(f.value("title", ""))
           << "</figcaption></figure>\n";
    }
  }
  // For readers and for the headless-browser test: how many figures actually loaded.
  html << "<p id=\"image-check\">images: not checked</p>\n"
       << "<script>window.addEventListener('load',function(){var im=document.images,ok=0;"
       << "for(var k=0;k<im.length;k++){if(im[k].complete&&im[k].naturalWidth>0)ok++;}"
       << "document.getElementById('image-check').textContent='images: '+ok+' of '+im.length+"
       << "' loaded';});</script>\n";
  if (report.contains("attribution")) {
    html << "<p><small>" << Escape(report["attribution"].get<std::string>()) << "</small></p>\n";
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
