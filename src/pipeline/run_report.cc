#include "run_report.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "facemvs/core/dense_io.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/landmarks_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/eval/geometry_metrics.h"
#include "facemvs/eval/report.h"
#include "facemvs/render/renderer.h"

namespace facemvs {
namespace {

// three.js from Debian's libjs-three (r111): the classic scripts, which work from file://.
constexpr const char* kThreeDir = "/usr/share/javascript/three";

std::string Base64(const std::string& bytes) {
  static const char* table = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  for (size_t i = 0; i < bytes.size(); i += 3) {
    const uint32_t b0 = static_cast<uint8_t>(bytes[i]);
    const uint32_t b1 = i + 1 < bytes.size() ? static_cast<uint8_t>(bytes[i + 1]) : 0;
    const uint32_t b2 = i + 2 < bytes.size() ? static_cast<uint8_t>(bytes[i + 2]) : 0;
    const uint32_t v = b0 << 16 | b1 << 8 | b2;
    out += table[v >> 18 & 63];
    out += table[v >> 12 & 63];
    out += i + 1 < bytes.size() ? table[v >> 6 & 63] : '=';
    out += i + 2 < bytes.size() ? table[v & 63] : '=';
  }
  return out;
}

// A colour-mapped PNG of a float map over its valid (> 0) values.
void WriteColorMap(const cv::Mat& map, const std::string& path, int colormap) {
  cv::Mat valid = map > 0;
  double lo = 0, hi = 1;
  cv::minMaxLoc(map, &lo, &hi, nullptr, nullptr, valid);
  cv::Mat scaled;
  map.convertTo(scaled, CV_8U, hi > lo ? 255.0 / (hi - lo) : 1,
                hi > lo ? -lo * 255.0 / (hi - lo) : 0);
  cv::Mat color;
  cv::applyColorMap(scaled, color, colormap);
  color.setTo(cv::Scalar::all(0), valid == 0);
  WriteImage(path, color);
}

class ReportWriter {
 public:
  explicit ReportWriter(const RunReportInputs& in) : in_(in), o_(*in.options), report_(in.report) {
    CreateDirs(At("eval/figures"));
    if (FileExists(At("eval/cameras_all/cameras.txt"))) {
      cameras_ = ReadSparseModelText(At("eval/cameras_all"));
    }
    for (const auto& [id, image] : cameras_.images) names_.push_back(image.name);
    std::sort(names_.begin(), names_.end());
    if (FileExists(At("eval/cameras_holdout/cameras.txt"))) {
      for (const auto& [id, image] : ReadSparseModelText(At("eval/cameras_holdout")).images) {
        held_out_.insert(image.name);
      }
    }
  }

  nlohmann::json Write() {
    Capture();
    HeldOutViews();
    DenseFigures();
    Geometry();
    CameraLayout();
    Fit();
    Texture();
    Viewer();
    nlohmann::json stage_rows = nlohmann::json::array();
    double total = 0;
    for (const auto& st : in_.stages) {
      stage_rows.push_back({{"name", st.name}, {"status", st.status}, {"seconds", st.seconds}});
      total += st.seconds;
    }
    report_["stages"] = stage_rows;
    report_["seconds_total"] = total;
    points_["fused"] =
        FileExists(At("fused.ply")) ? ReadPlyFile(At("fused.ply")).vertices.size() : 0;
    report_["points"] = points_;
    report_["figures"] = figures_;
    if (FileExists(At("pose_sources.json"))) {
      report_["pose_sources"] = nlohmann::json::parse(ReadFileToString(At("pose_sources.json")));
    }
    if (report_.contains("fit")) {
      report_["attribution"] =
          "Face model: ICT Face Model Light, (c) 2020 USC Institute for Creative Technologies, "
          "MIT License.";
    }
    report_["note"] =
        "Held-out views are kept out of every reconstruction stage. Renders show the textured "
        "mesh, unlit. Held-out figures count the pixels of each photo's evaluation mask that the "
        "mesh misses as errors.";
    WriteReport(report_, At("eval/report.json"), At("eval/report.html"));
    return report_;
  }

 private:
  std::string At(const std::string& p) const { return JoinPath(in_.workspace, p); }

  void Capture() {
    nlohmann::json capture = {{"photos_dir", o_.PhotosDir()},
                              {"cameras_from", o_.cameras_from},
                              {"views_registered", cameras_.images.size()},
                              {"views_held_out", held_out_.size()}};
    std::set<std::string> formats;
    int photos = 0;
    for (const auto& name : ListDirectory(o_.PhotosDir())) {
      const std::string ext = FileExtensionLower(name);
      if (ext.empty()) continue;
      formats.insert(ext.substr(1));
      ++photos;
    }
    capture["photos"] = photos;
    capture["formats"] = formats;
    if (!cameras_.cameras.empty()) {
      const Camera& camera = cameras_.cameras.begin()->second;
      capture["width"] = camera.width;
      capture["height"] = camera.height;
    }
    if (o_.IsVideo() && FileExists(At("frames.json"))) {
      // Which frames were kept and why (frames.json less its options).
      nlohmann::json frames =
          nlohmann::json::parse(ReadFileToString(At("frames.json")), nullptr, false);
      if (!frames.is_discarded()) {
        frames.erase("options");
        capture["video"] = frames;
      }
    }
    report_["capture"] = capture;
  }

  // Photo, render and error map of every held-out view, side by side, at the render's size.
  void HeldOutViews() {
    nlohmann::json rows = nlohmann::json::array();
    std::map<std::string, nlohmann::json> measured;
    if (report_.contains("images") && report_["images"].contains("per_view")) {
      for (const auto& v : report_["images"]["per_view"]) measured[v.value("name", "")] = v;
    }
    for (const std::string& name : names_) {
      if (!held_out_.count(name)) continue;
      const std::string stem = FileStem(name);
      const std::string render = "renders_embree/" + stem + ".png";
      if (!FileExists(At("eval/" + render)) || !FileExists(At("images/" + name))) continue;
      const cv::Mat image = ReadImage(At("eval/" + render));
      cv::Mat photo = ReadImage(At("images/" + name));
      if (photo.size() != image.size())
        cv::resize(photo, photo, image.size(), 0, 0, cv::INTER_AREA);
      // JPEG whatever the photo's format (a browser shows no TIFF).
      WriteImage(At("eval/figures/" + stem + "_photo.jpg"), photo);
      cv::Mat diff, grey, heat;
      cv::absdiff(photo, image, diff);
      cv::cvtColor(diff, grey, cv::COLOR_BGR2GRAY);
      grey.convertTo(grey, CV_8U, 4.0);
      cv::applyColorMap(grey, heat, cv::COLORMAP_INFERNO);
      // Only the evaluation mask is measured: grey elsewhere.
      const std::string mask_path = At("eval/masks/" + stem + ".png");
      if (FileExists(mask_path)) {
        cv::Mat mask = ReadGrayImage(mask_path);
        if (mask.size() != heat.size())
          cv::resize(mask, mask, heat.size(), 0, 0, cv::INTER_NEAREST);
        heat.setTo(cv::Scalar::all(96), mask == 0);
      }
      WriteImage(At("eval/figures/" + stem + "_error.png"), heat);
      nlohmann::json row = {{"name", name},
                            {"photo", "figures/" + stem + "_photo.jpg"},
                            {"render", render},
                            {"error", "figures/" + stem + "_error.png"}};
      if (FileExists(At("eval/masks/" + stem + ".png"))) row["mask"] = "masks/" + stem + ".png";
      if (measured.count(stem)) {
        for (const char* k : {"psnr", "ssim", "coverage", "psnr_covered"}) {
          if (measured[stem].contains(k)) row[k] = measured[stem][k];
        }
      }
      rows.push_back(row);
      if (still_.empty()) still_ = render;
    }
    report_["held_out_views"] = rows;
  }

  // Depth, confidence and landmarks of the first and last reference views.
  void DenseFigures() {
    const std::string fusion_cfg = At("dense/stereo/fusion.cfg");
    if (!FileExists(fusion_cfg)) return;
    std::istringstream lines(ReadFileToString(fusion_cfg));
    std::vector<std::string> views;
    for (std::string line; std::getline(lines, line);) {
      if (!line.empty()) views.push_back(line);
    }
    for (size_t k = 0; k < views.size() && k < 2; ++k) {
      const std::string& name = views[k * (views.size() - 1)];
      const std::string stem = FileStem(name);
      const std::string depth = At("dense/stereo/depth_maps/" + name + ".geometric.bin");
      const std::string conf = At("dense/stereo/confidence_maps/" + name + ".bin");
      if (FileExists(depth)) {
        WriteColorMap(ReadDenseMapFile(depth), At("eval/figures/" + stem + "_depth.png"),
                      cv::COLORMAP_TURBO);
        figures_.push_back({{"title", "Depth map of " + name + " (near: blue, far: red)"},
                            {"path", "figures/" + stem + "_depth.png"}});
      }
      if (FileExists(conf)) {
        WriteColorMap(ReadDenseMapFile(conf), At("eval/figures/" + stem + "_confidence.png"),
                      cv::COLORMAP_VIRIDIS);
        figures_.push_back(
            {{"title", "Depth confidence of " + name + " (low: purple, high: yellow)"},
             {"path", "figures/" + stem + "_confidence.png"}});
      }
      const std::string lm = At("landmarks/" + stem + ".txt");
      if (FileExists(lm) && FileExists(At("images/" + name))) {
        cv::Mat photo = ReadImage(At("images/" + name));
        for (const auto& p : ReadLandmarks(lm)) {
          cv::circle(photo, cv::Point2d(p.x(), p.y()), 2, cv::Scalar(0, 255, 0), -1);
        }
        WriteImage(At("eval/figures/" + stem + "_landmarks.jpg"), photo);
        figures_.push_back({{"title", "Face landmarks found in " + name},
                            {"path", "figures/" + stem + "_landmarks.jpg"}});
      }
    }
  }

  // Distances of the mesh to the reference: a histogram, and painted on the mesh seen from
  // a held-out camera (0 to 1 mm, turbo).
  void Geometry() {
    if (!FileExists(At("mesh/mesh.ply"))) return;
    mesh_ = ReadPlyFile(At("mesh/mesh.ply"));
    points_["mesh_faces"] = mesh_.faces.size();
    if (o_.reference_mesh.empty() || mesh_.vertices.empty() || cameras_.images.empty()) return;
    Sim3d to_reference;
    if (!o_.reference_cameras.empty()) {
      to_reference = AlignCameraCenters(cameras_, ReadSparseModelText(o_.reference_cameras));
    }
    const TriangleMesh reference = ReadMeshFile(o_.reference_mesh);
    const std::vector<double> distance = DistancesToMesh(reference, mesh_, to_reference);
    constexpr double kBinMm = 0.1;
    constexpr int kBins = 20;
    std::vector<int> counts(kBins + 1, 0);
    for (double d : distance) {
      ++counts[std::min(kBins, static_cast<int>(1000 * d / kBinMm))];
    }
    if (report_.contains("geometry")) {
      report_["geometry"]["histogram"] = {{"bin_mm", kBinMm}, {"counts", counts}};
    }
    cv::Mat level(1, static_cast<int>(distance.size()), CV_8U);
    for (size_t i = 0; i < distance.size(); ++i) {
      level.at<uchar>(0, static_cast<int>(i)) =
          static_cast<uchar>(std::min(255.0, 255.0 * distance[i] / 0.001));
    }
    cv::Mat rgb;
    cv::applyColorMap(level, rgb, cv::COLORMAP_TURBO);
    TriangleMesh painted = mesh_;
    painted.colors.resize(painted.vertices.size());
    for (size_t i = 0; i < painted.vertices.size(); ++i) {
      const cv::Vec3b color = rgb.at<cv::Vec3b>(0, static_cast<int>(i));
      painted.colors[i] = Eigen::Vector3f(color[2], color[1], color[0]) / 255.0f;
    }
    const Image* view = ViewCamera();
    if (!view) return;
    RenderOptions unlit;
    unlit.unlit = true;
    auto renderer = CreateRenderer(RendererType::kEmbree, painted, unlit);
    const RenderResult r = renderer->Render(cameras_.CameraOf(*view), view->cam_from_world);
    cv::Mat out;
    r.color.convertTo(out, CV_8UC3, 255.0);
    out.setTo(cv::Scalar::all(255), r.mask == 0);
    WriteImage(At("eval/figures/geometry_error.png"), out);
    figures_.push_back(
        {{"title",
          "Distance to the reference mesh, 0 (blue) to 1 mm (red), seen from " + view->name},
         {"path", "figures/geometry_error.png"}});
  }

  // The middle held-out camera (else the middle camera): the figures' and viewer's view.
  const Image* ViewCamera() const {
    std::vector<std::string> pool;
    for (const auto& n : names_) {
      if (held_out_.count(n)) pool.push_back(n);
    }
    if (pool.empty()) pool = names_;
    if (pool.empty()) return nullptr;
    const std::string& name = pool[pool.size() / 2];
    for (const auto& [id, image] : cameras_.images) {
      if (image.name == name) return &image;
    }
    return nullptr;
  }

  // Camera centres seen along the axis they vary least along (from above, for an arc).
  void CameraLayout() {
    if (cameras_.images.size() < 3) return;
    std::vector<Eigen::Vector3d> centres;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const auto& [id, image] : cameras_.images) {
      centres.push_back(image.ProjectionCenter());
      mean += centres.back();
    }
    mean /= centres.size();
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (const auto& c : centres) cov += (c - mean) * (c - mean).transpose();
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
    const Eigen::Vector3d u = eig.eigenvectors().col(2), v = eig.eigenvectors().col(1);
    nlohmann::json views = nlohmann::json::array();
    const nlohmann::json sources =
        FileExists(At("pose_sources.json"))
            ? nlohmann::json::parse(ReadFileToString(At("pose_sources.json")))
            : nlohmann::json::object();
    for (const auto& [id, image] : cameras_.images) {
      const Eigen::Vector3d d = image.ProjectionCenter() - mean;
      // Where the camera looks: its optical axis in the same plane.
      const Eigen::Vector3d axis =
          image.cam_from_world.rotation.inverse() * Eigen::Vector3d::UnitZ();
      nlohmann::json view = {{"name", image.name}, {"u", d.dot(u)},
                             {"v", d.dot(v)},      {"du", axis.dot(u)},
                             {"dv", axis.dot(v)},  {"held_out", held_out_.count(image.name) > 0}};
      if (sources.contains("views") && sources["views"].contains(image.name)) {
        view["source"] = sources["views"][image.name];
      }
      views.push_back(view);
    }
    report_["camera_layout"] = {{"views", views}};
  }

  // The fitted model: its metric scale and the face's size in millimetres.
  void Fit() {
    if (!FileExists(At("fit/fit.json"))) return;
    const auto fit = nlohmann::json::parse(ReadFileToString(At("fit/fit.json")));
    nlohmann::json out = {{"scale", fit["scale"]},
                          {"scale_stddev", fit["scale_stddev"]},
                          {"landmark_rms_mm", fit["landmarks"]["rms_mm"]},
                          {"point_rms_mm", fit["points"]["refined_rms_mm"]}};
    if (FileExists(At("fit/landmarks3d_3dmm.txt"))) {
      std::map<int, Eigen::Vector3d> l;
      for (const auto& p : ReadLandmarks3D(At("fit/landmarks3d_3dmm.txt"))) l[p.id] = p.point;
      // In the model's metric frame: the workspace's distances divided by the fitted scale.
      const double to_mm = 1000 / (fit["scale_from"] == "model" ? 1.0 : fit["scale"].get<double>());
      if (l.count(0) && l.count(16)) out["face_width_mm"] = to_mm * (l[0] - l[16]).norm();
      if (l.count(8) && l.count(27)) out["face_height_mm"] = to_mm * (l[8] - l[27]).norm();
    }
    if (fit.contains("regularize")) {
      points_["regularize_dropped"] = fit["regularize"]["dropped"];
      points_["regularize_added"] = fit["regularize"]["added"];
      points_["regularized"] = fit["regularize"]["output"];
    }
    report_["fit"] = out;
  }

  void Texture() {
    if (!FileExists(At("texture/texture.json")) || !FileExists(At("texture/face.png"))) return;
    report_["texture"] = nlohmann::json::parse(ReadFileToString(At("texture/texture.json")));
    cv::Mat atlas = ReadImage(At("texture/face.png"));
    const double shrink = std::min(1.0, 1024.0 / atlas.cols);
    cv::resize(atlas, atlas, cv::Size(), shrink, shrink, cv::INTER_AREA);
    WriteImage(At("eval/figures/texture_atlas.jpg"), atlas);
    figures_.push_back(
        {{"title", "Texture atlas (" +
                       std::to_string(report_["texture"]["face"]["charts"].get<int>()) +
                       " charts)"},
         {"path", "figures/texture_atlas.jpg"}});
  }

  // texture/face.glb in the page: three.js copied beside it, the GLB as a script (a page
  // opened from disk may not fetch files), the camera of a held-out view to start from.
  void Viewer() {
    const std::string glb = At("texture/face.glb");
    if (!FileExists(glb)) return;
    nlohmann::json viewer;
    const std::vector<std::pair<std::string, std::string>> scripts = {
        {"three.min.js", "three.min.js"},
        {"examples/js/loaders/GLTFLoader.js", "GLTFLoader.js"},
        {"examples/js/controls/OrbitControls.js", "OrbitControls.js"}};
    bool have_three = true;
    for (const auto& [from, to] : scripts) {
      const std::string source = JoinPath(kThreeDir, from);
      if (!FileExists(source)) {
        have_three = false;
        break;
      }
      CreateDirs(At("eval/js"));
      WriteFileAtomic(At("eval/js/" + to), ReadFileToString(source));
    }
    if (!have_three) {
      LogWarning(
          "report: three.js is not installed (Debian package libjs-three); the page shows "
          "a still image instead of the 3D view");
    } else {
      WriteFileAtomic(At("eval/js/face_glb.js"),
                      "window.FACEMVS_GLB = \"" + Base64(ReadFileToString(glb)) + "\";\n");
      viewer["scripts"] = {"js/three.min.js", "js/GLTFLoader.js", "js/OrbitControls.js",
                           "js/face_glb.js"};
    }
    if (const Image* view = ViewCamera()) {
      const Eigen::Vector3d eye = view->ProjectionCenter();
      const Eigen::Quaterniond world_from_cam = view->cam_from_world.rotation.inverse();
      const Eigen::Vector3d up = world_from_cam * -Eigen::Vector3d::UnitY();  // image up
      const Eigen::Vector3d forward = world_from_cam * Eigen::Vector3d::UnitZ();
      Eigen::Vector3d target = eye + forward;
      if (!mesh_.vertices.empty()) {
        Eigen::Vector3d centre = Eigen::Vector3d::Zero();
        for (const auto& p : mesh_.vertices) centre += p.cast<double>();
        centre /= mesh_.vertices.size();
        target = centre;  // the view orbits the mesh
      }
      const Camera& camera = cameras_.CameraOf(*view);
      viewer["eye"] = {eye.x(), eye.y(), eye.z()};
      viewer["target"] = {target.x(), target.y(), target.z()};
      viewer["up"] = {up.x(), up.y(), up.z()};
      viewer["fov_deg"] =
          2 * std::atan(0.5 * camera.height / camera.GetIntrinsics().fy) * 180 / M_PI;
      viewer["aspect"] = static_cast<double>(camera.width) / camera.height;
      viewer["view"] = view->name;
    }
    if (!still_.empty()) viewer["still"] = still_;
    report_["viewer"] = viewer;
  }

  const RunReportInputs& in_;
  const RunOptions& o_;
  nlohmann::json report_;
  nlohmann::json figures_ = nlohmann::json::array();
  nlohmann::json points_ = nlohmann::json::object();
  SparseModel cameras_;
  std::vector<std::string> names_;
  std::set<std::string> held_out_;
  TriangleMesh mesh_;
  std::string still_;
};

}  // namespace

nlohmann::json WriteRunReport(const RunReportInputs& in) { return ReportWriter(in).Write(); }

}  // namespace facemvs
