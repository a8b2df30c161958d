#include "facemvs/mvs/depth_stage.h"

#include <algorithm>
#include <chrono>
#include <Eigen/Dense>
#include <fstream>
#include <sstream>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/camera_json.h"
#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/landmarks_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/progress.h"
#include "facemvs/core/sparse_model.h"

namespace facemvs {
namespace {

// An undistorted, possibly smaller, copy of each photo and its pinhole camera.
SparseModel Undistort(const SparseModel& model, const std::string& workspace, int max_size,
                      std::map<int, cv::Mat>* images) {
  SparseModel out = model;
  out.points3D.clear();
  for (auto& [id, image] : out.images) image.points2D.clear();
  std::map<int, Camera> pinholes;
  std::map<int, std::pair<cv::Mat, cv::Mat>> maps;
  for (const auto& [id, camera] : model.cameras) {
    Camera pinhole = camera.Undistorted();
    const int long_side = std::max(camera.width, camera.height);
    if (long_side > max_size) {
      const double s = static_cast<double>(max_size) / long_side;
      pinhole = ResizeCamera(pinhole, static_cast<int>(std::lround(camera.width * s)),
                             static_cast<int>(std::lround(camera.height * s)));
    }
    pinhole.camera_id = id;
    cv::Mat mx(pinhole.height, pinhole.width, CV_32F), my(pinhole.height, pinhole.width, CV_32F);
    for (int y = 0; y < pinhole.height; ++y) {
      for (int x = 0; x < pinhole.width; ++x) {
        const Eigen::Vector2d p = camera.ImgFromCam(pinhole.CamFromImg({x + 0.5, y + 0.5}));
        mx.at<float>(y, x) = static_cast<float>(p.x() - 0.5);
        my.at<float>(y, x) = static_cast<float>(p.y() - 0.5);
      }
    }
    maps[id] = {mx, my};
    pinholes[id] = pinhole;
  }
  out.cameras = pinholes;
  const std::string dir = JoinPath(workspace, "dense/images");
  CreateDirs(dir);
  for (const auto& [id, image] : model.images) {
    const std::string path = JoinPath(workspace, "images/" + image.name);
    if (!FileExists(path)) {
      ThrowError("depth: image '", path, "' listed in sparse/images.txt is missing; put the photo ",
                 "there or re-run sfm/import.");
    }
    const cv::Mat photo = ReadImage(path);
    const Camera& camera = model.CameraOf(image);
    if (photo.cols != camera.width || photo.rows != camera.height) {
      ThrowError("depth: image '", path, "' is ", photo.cols, "x", photo.rows, " but its camera is ",
                 camera.width, "x", camera.height, ".");
    }
    cv::Mat undistorted;
    const auto& m = maps.at(image.camera_id);
    // INTER_AREA is not available in remap: pre-blur when shrinking to limit aliasing.
    cv::Mat source = photo;
    const double shrink = static_cast<double>(camera.width) / out.cameras.at(image.camera_id).width;
    if (shrink > 1.2) cv::GaussianBlur(photo, source, cv::Size(0, 0), 0.5 * shrink);
    cv::remap(source, undistorted, m.first, m.second, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    WriteImage(JoinPath(dir, image.name), undistorted);
    (*images)[id] = undistorted;
  }
  WriteSparseModelText(out, JoinPath(workspace, "dense/sparse"));
  return out;
}

DepthRange RangeFor(const SparseModel& model, const Image& image, const std::string& workspace,
                    double margin, std::string* source) {
  std::vector<double> depths;
  for (const auto& [pid, p] : model.points3D) {
    const double z = (image.cam_from_world * p.xyz).z();
    if (z > 0) depths.push_back(z);
  }
  if (depths.size() < 20) {
    const std::string lm = JoinPath(workspace, "landmarks3d.txt");
    if (FileExists(lm)) {
      for (const Landmark3D& l : ReadLandmarks3D(lm)) {
        const double z = (image.cam_from_world * l.point).z();
        if (z > 0) depths.push_back(z);
      }
      if (depths.size() >= 20) {
        // Landmarks span the face; the head reaches a little further.
        std::sort(depths.begin(), depths.end());
        *source = "3D landmarks";
        return {std::max(0.01, depths.front() - 0.05) * (1 - margin),
                (depths.back() + 0.08) * (1 + margin)};
      }
      depths.clear();
    }
  } else {
    std::sort(depths.begin(), depths.end());
    *source = "sparse points";
    const double lo = depths[depths.size() / 100], hi = depths[depths.size() * 99 / 100];
    return {lo * (1 - margin), hi * (1 + margin)};
  }
  // The camera arrangement: the point nearest to all optical axes is the head; a head is
  // within 0.2 m of its centre.
  Eigen::Vector3d center, forward;
  if (!EstimateCaptureFrame(model, &center, &forward)) {
    ThrowError("depth: no depth range can be found for '", image.name,
               "': the model has no sparse points or 3D landmarks and the cameras do not look at a ",
               "common point; run sfm or landmarks first.");
  }
  const double z = (image.cam_from_world * center).z();
  if (z <= 0.2) {
    ThrowError("depth: the scene centre lies behind or too close to camera of '", image.name,
               "'; no depth range can be found.");
  }
  *source = "camera arrangement";
  return {(z - 0.2) * (1 - margin), (z + 0.2) * (1 + margin)};
}

// Tie points for `colmap stereo_fusion`: COLMAP 3.8 fuses a pixel only across the views that
// share sparse points with its view, so the dense model carries a grid sample of the
// consistent depths as 3D points whose tracks are the views that agree on them.
void AddTiePoints(const std::map<int, cv::Mat>& geometric, int step, SparseModel* model) {
  struct View {
    int id;
    Eigen::Matrix3d k;
    const cv::Mat* depth;
  };
  std::vector<View> views;
  for (const auto& [id, depth] : geometric) {
    views.push_back({id, model->CameraOf(model->images.at(id)).CalibrationMatrix(), &depth});
  }
  int64_t next_id = 1;
  for (const View& ref : views) {
    const Image& ref_image = model->images.at(ref.id);
    const Eigen::Matrix3d k_inv = ref.k.inverse();
    const Rigid3d world_from_ref = ref_image.cam_from_world.Inverse();
    for (int y = step / 2; y < ref.depth->rows; y += step) {
      for (int x = step / 2; x < ref.depth->cols; x += step) {
        const float d = ref.depth->at<float>(y, x);
        if (d <= 0) continue;
        const Eigen::Vector3d point_in_world =
            world_from_ref * Eigen::Vector3d(d * (k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1)));
        Point3D point;
        point.point3D_id = next_id;
        point.xyz = point_in_world;
        point.error = 0.5;
        std::vector<std::pair<int, Eigen::Vector2d>> seen;
        for (const View& v : views) {
          const Eigen::Vector3d p = model->images.at(v.id).cam_from_world * point_in_world;
          if (p.z() <= 0) continue;
          const Eigen::Vector3d q = v.k * p / p.z();
          const int sx = static_cast<int>(q.x()), sy = static_cast<int>(q.y());
          if (q.x() < 0 || q.y() < 0 || sx >= v.depth->cols || sy >= v.depth->rows) continue;
          const float ds = v.depth->at<float>(sy, sx);
          if (ds <= 0 || std::abs(ds - p.z()) > 0.01 * p.z()) continue;
          seen.emplace_back(v.id, q.head<2>());
        }
        if (seen.size() < 2) continue;
        for (const auto& [id, xy] : seen) {
          Image& image = model->images.at(id);
          point.track.push_back({id, static_cast<int>(image.points2D.size())});
          image.points2D.push_back({xy, next_id});
        }
        model->points3D[next_id++] = std::move(point);
      }
    }
  }
}

}  // namespace

void DepthStageOptions::Check() const {
  if (workspace.empty()) ThrowError("depth needs --workspace.");
  if (max_image_size < 64) ThrowError("--max-image-size must be at least 64.");
  sweep.Check();
  consistency.Check();
}

DepthStageSummary RunDepthStage(const DepthStageOptions& o) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  const std::string sparse = JoinPath(o.workspace, "sparse");
  if (!FileExists(JoinPath(sparse, "cameras.txt")) && !FileExists(JoinPath(sparse, "cameras.bin"))) {
    ThrowError("depth: workspace '", o.workspace, "' has no cameras (sparse/cameras.txt); run sfm ",
               "or import first.");
  }
  const SparseModel original = ReadSparseModel(sparse);
  if (original.images.size() < 2) ThrowError("depth: the workspace needs at least 2 posed images.");
  std::map<int, cv::Mat> images;
  const SparseModel model = Undistort(original, o.workspace, o.max_image_size, &images);
  const std::string stereo = JoinPath(o.workspace, "dense/stereo");
  for (const char* d : {"depth_maps", "normal_maps", "confidence_maps"}) {
    CreateDirs(JoinPath(stereo, d));
  }

  DepthStageSummary summary;
  std::map<int, cv::Mat> photometric;
  std::map<int, std::vector<int>> sources;
  double evaluations = 0, sweep_seconds = 0;
  Progress progress("depth", model.images.size());
  for (const auto& [id, image] : model.images) {
    const std::vector<int> src = SelectSourceViews(model, id, o.sweep);
    if (src.empty()) {
      LogWarning("depth: ", image.name, " has no source view within ", o.sweep.min_angle_deg, "-",
                 o.sweep.max_angle_deg, " degrees; skipped");
      summary.skipped.push_back(image.name);
      progress.Tick();
      continue;
    }
    std::string range_source;
    const DepthRange range = RangeFor(original, image, o.workspace, o.range_margin,
                                      &range_source);
    summary.range_source = range_source;
    cv::Mat mask;
    const std::string mask_path = JoinPath(o.workspace, "masks/" + FileStem(image.name) + ".png");
    if (o.use_masks && FileExists(mask_path)) {
      mask = ReadGrayImage(mask_path);
      const cv::Size size = images.at(id).size();
      if (mask.size() != size) cv::resize(mask, mask, size, 0, 0, cv::INTER_NEAREST);
    }
    const auto t0 = std::chrono::steady_clock::now();
    DepthMapResult r = ComputeDepthMap(model, images, id, src, range, o.sweep, mask);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    sweep_seconds += dt;
    evaluations += r.evaluations;
    WriteDenseMapFile(r.depth, JoinPath(stereo, "depth_maps/" + image.name + ".photometric.bin"));
    cv::Mat confidence = 1.0f - cv::min(r.cost, 1.0f);
    confidence.setTo(0, r.depth == 0);
    WriteDenseMapFile(confidence, JoinPath(stereo, "confidence_maps/" + image.name + ".bin"));
    photometric[id] = r.depth;
    sources[id] = src;
    progress.Tick();
  }
  progress.Finish();
  if (photometric.empty()) {
    ThrowError("depth: no view has a neighbour within ", o.sweep.min_angle_deg, "-",
               o.sweep.max_angle_deg, " degrees; the capture needs overlapping views.");
  }
  // stereo_fusion names images by their index in the dense model's images file.
  std::map<int, int32_t> index_of;
  for (const auto& [id, image] : model.images) {
    index_of[id] = static_cast<int32_t>(index_of.size());
  }
  CreateDirs(JoinPath(stereo, "consistency_graphs"));
  std::string patch_text, fusion_text;
  std::map<int, cv::Mat> geometric_maps;
  for (const auto& [id, depth] : photometric) {
    const Image& image = model.images.at(id);
    ConsistencyGraph graph;
    const cv::Mat geometric =
        FilterConsistent(model, photometric, id, sources[id], o.consistency, &graph);
    for (size_t i = 0; i < graph.data.size(); i += 3 + graph.data[i + 2]) {
      for (int k = 0; k < graph.data[i + 2]; ++k) {
        graph.data[i + 3 + k] = index_of.at(graph.data[i + 3 + k]);
      }
    }
    WriteConsistencyGraphFile(
        graph, JoinPath(stereo, "consistency_graphs/" + image.name + ".geometric.bin"));
    WriteDenseMapFile(geometric, JoinPath(stereo, "depth_maps/" + image.name + ".geometric.bin"));
    geometric_maps[id] = geometric;
    const cv::Mat normals = NormalsFromDepth(model.CameraOf(image), geometric);
    WriteDenseMapFile(normals, JoinPath(stereo, "normal_maps/" + image.name + ".geometric.bin"));
    WriteDenseMapFile(NormalsFromDepth(model.CameraOf(image), depth),
                      JoinPath(stereo, "normal_maps/" + image.name + ".photometric.bin"));
    patch_text += image.name + "\n";
    std::string names;
    for (int s : sources[id]) names += (names.empty() ? "" : ", ") + model.images.at(s).name;
    patch_text += names + "\n";
    fusion_text += image.name + "\n";
  }
  SparseModel with_ties = model;
  AddTiePoints(geometric_maps, 16, &with_ties);
  WriteSparseModelText(with_ties, JoinPath(o.workspace, "dense/sparse"));
  WriteFileAtomic(JoinPath(stereo, "patch-match.cfg"), patch_text);
  WriteFileAtomic(JoinPath(stereo, "fusion.cfg"), fusion_text);
  summary.views = static_cast<int>(photometric.size());
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  summary.evaluations_per_second = sweep_seconds > 0 ? evaluations / sweep_seconds : 0;
  return summary;
}

}  // namespace facemvs
