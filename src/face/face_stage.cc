#include "facemvs/face/face_stage.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/core/utility.hpp>
#include <optional>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/progress.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/morph/fit.h"
#include "facemvs/morph/morphable_model.h"
#include "facemvs/render/renderer.h"

namespace facemvs {

namespace {
void WriteFive(const Landmarks2D& points, const std::string& path) {
  const auto five = FivePoints(points);
  WriteStreamAtomic(path, [&](std::ostream& out) {
    out.precision(10);
    for (const auto& p : five) out << p.x() << " " << p.y() << "\n";
  });
}
}  // namespace

void LandmarksStageOptions::Check() const {
  if (workspace.empty()) ThrowError("landmarks needs --workspace.");
  if (!(min_face_fraction >= 0 && min_face_fraction <= 1)) {
    ThrowError("--min-face-fraction must be in [0, 1].");
  }
  detector.Check();
  triangulation.Check();
  if (check_cameras) camera_check.Check();
}

LandmarksSummary RunLandmarksStage(const LandmarksStageOptions& o) {
  o.Check();
  const SparseModel model = ReadSparseModel(JoinPath(o.workspace, "sparse"));
  const LandmarkDetector detector(o.detector);
  const std::string images = JoinPath(o.workspace, "images");
  // The stage owns these files: those of an earlier run must not outlive it.
  {
    std::error_code ec;
    std::filesystem::remove(JoinPath(o.workspace, "landmarks3d.txt"), ec);
    std::filesystem::remove(JoinPath(o.workspace, "camera_check.json"), ec);
  }
  for (const char* dir : {"landmarks", "landmarks5"}) {
    std::error_code ec;
    std::filesystem::remove_all(JoinPath(o.workspace, dir), ec);
    CreateDirs(JoinPath(o.workspace, dir));
  }
  LandmarksSummary summary;
  summary.images = static_cast<int>(model.images.size());
  std::map<int, Landmarks2D> per_image;
  std::vector<const Image*> order;
  for (const auto& [id, image] : model.images) order.push_back(&image);
  std::vector<std::vector<FaceDetection>> found(order.size());
  Progress progress("landmarks", order.size());
  cv::parallel_for_(cv::Range(0, static_cast<int>(order.size())), [&](const cv::Range& range) {
    for (int i = range.start; i < range.end; ++i) {
      found[i] = detector.Detect(ReadImage(JoinPath(images, order[i]->name)));
      progress.Tick();
    }
  });
  progress.Finish();
  for (size_t i = 0; i < order.size(); ++i) {
    const Image& image = *order[i];
    if (found[i].empty()) {
      summary.no_face.push_back(image.name);
      continue;
    }
    // The largest face: a capture of one still subject.
    const Landmarks2D& points = found[i][0].points;
    per_image[image.image_id] = points;
    summary.detected.push_back(image.name);
    const std::string stem = FileStem(image.name);
    WriteLandmarks(points, JoinPath(o.workspace, "landmarks/" + stem + ".txt"));
    WriteFive(points, JoinPath(o.workspace, "landmarks5/" + stem + ".txt"));
  }
  if (summary.detected.empty()) {
    ThrowError("landmarks: no face was found in any of the ", order.size(), " images in '", images,
               "'; the face must be visible, upright and at least 80 pixels wide (in photos over "
               "1600 pixels, 5 % of their longer side).");
  }
  // A statue, a poster or a false detection in a few photos of an object: not a face capture.
  const size_t needed = std::max<size_t>(
      3, static_cast<size_t>(std::ceil(o.min_face_fraction * static_cast<double>(order.size()))));
  if (summary.detected.size() < needed) {
    ThrowError("landmarks: a face was found in only ", summary.detected.size(), " of ",
               order.size(), " images in '", images, "'; a face capture needs it in at least ",
               needed, " (3, and ", std::lround(100 * o.min_face_fraction),
               "% of the photos; more frontal views help).");
  }
  std::vector<Landmark3D> landmarks = TriangulateLandmarks(model, per_image, o.triangulation);
  // Several faces in a view (a poster, a bystander): keep the one where the 3D landmarks,
  // triangulated over all views with RANSAC, project.
  bool reselected = false;
  if (landmarks.size() >= 40) {
    std::map<int, Eigen::Vector3d> by_id;
    for (const auto& l : landmarks) by_id[l.id] = l.point;
    for (size_t i = 0; i < order.size(); ++i) {
      if (found[i].size() < 2) continue;
      const Image& image = *order[i];
      const Camera& camera = model.CameraOf(image);
      size_t best = 0;
      double best_distance = 1e18;
      for (size_t f = 0; f < found[i].size(); ++f) {
        std::vector<double> d;
        for (int id = 27; id < kNumLandmarks; ++id) {
          auto it = by_id.find(id);
          if (it == by_id.end()) continue;
          const Eigen::Vector3d pc = image.cam_from_world * it->second;
          if (pc.z() > 0) d.push_back((camera.Project(pc) - found[i][f].points[id]).norm());
        }
        if (d.empty()) continue;
        std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
        if (d[d.size() / 2] < best_distance) best_distance = d[d.size() / 2], best = f;
      }
      summary.several_faces.push_back(image.name);
      if (best == 0) continue;
      std::swap(found[i][0], found[i][best]);
      LogInfo("landmarks: ", image.name, ": kept the face that agrees with the other views, not ",
              "the largest");
      summary.reselected.push_back(image.name);
      per_image[image.image_id] = found[i][0].points;
      const std::string stem = FileStem(image.name);
      WriteLandmarks(found[i][0].points, JoinPath(o.workspace, "landmarks/" + stem + ".txt"));
      WriteFive(found[i][0].points, JoinPath(o.workspace, "landmarks5/" + stem + ".txt"));
      reselected = true;
    }
    if (reselected) landmarks = TriangulateLandmarks(model, per_image, o.triangulation);
  }
  if (o.check_cameras) {
    // Detections only: a view fitted from the projection below agrees by construction.
    summary.camera_checks = CheckCamerasWithLandmarks(model, per_image, o.camera_check);
    nlohmann::json views = nlohmann::json::array();
    for (const LandmarkCameraCheck& c : summary.camera_checks) {
      views.push_back({{"name", c.name},
                       {"landmarks", c.landmarks},
                       {"median_px", c.median_px},
                       {"threshold_px", c.threshold_px},
                       {"moved", c.moved}});
    }
    const nlohmann::json record = {
        {"method",
         "each view's detected landmarks 17-67 against their triangulation from the other views"},
        {"views", views}};
    WriteFileAtomic(JoinPath(o.workspace, "camera_check.json"), record.dump(2) + "\n");
  }
  // Views the detector missed (it is trained on near-frontal faces): where the 3D landmarks
  // project into the image from the front, fit the shape in the box the detector would have
  // given, and keep the fit when it agrees with the projection.
  if (landmarks.size() >= 40 && !summary.no_face.empty()) {
    std::map<int, Eigen::Vector3d> by_id;
    for (const auto& l : landmarks) by_id[l.id] = l.point;
    // Box from landmarks, learnt on the detected views: centre offset and size relative to the
    // landmarks' bounding box.
    double dx = 0, dy = 0, ds = 0;
    int count = 0;
    // Inner points only: the jaw line in 2D follows the silhouette, not the 3D contour. Those
    // triangulated, on the detected views as on the projections: at 20 degrees between
    // photos, a brow's end or a lip corner may be seen in one view only.
    const auto bounds = [&by_id](const Landmarks2D& p) {
      Eigen::AlignedBox2d b;
      for (int id = 17; id < kNumLandmarks; ++id) {
        if (by_id.count(id)) b.extend(p[id]);
      }
      return b;
    };
    for (size_t i = 0; i < order.size(); ++i) {
      if (found[i].empty()) continue;
      const Eigen::AlignedBox2d b = bounds(found[i][0].points);
      const cv::Rect& r = found[i][0].box;
      const double w = b.sizes().x();
      dx += (r.x + 0.5 * r.width - b.center().x()) / w;
      dy += (r.y + 0.5 * r.height - b.center().y()) / w;
      ds += r.width / w;
      ++count;
    }
    dx /= count, dy /= count, ds /= count;
    std::vector<std::string> still_missing;
    for (size_t i = 0; i < order.size(); ++i) {
      if (!found[i].empty()) continue;
      const Image& image = *order[i];
      const Camera& camera = model.CameraOf(image);
      Landmarks2D projected;
      bool complete = true;  // every triangulated landmark in front of the camera
      for (const auto& [id, point] : by_id) {
        const Eigen::Vector3d pc = image.cam_from_world * point;
        complete = complete && pc.z() > 0;
        if (complete) projected[id] = camera.Project(pc);
      }
      // Facing: within 55 degrees of the face direction (a rough estimate from eyes and
      // mouth); the fit-against-projection check below decides.
      Eigen::Vector3d center, forward;
      const double facing = FaceFrame(by_id, &center, &forward)
                                ? (image.ProjectionCenter() - center).normalized().dot(forward)
                                : -1;
      if (!complete || facing < std::cos(55 * M_PI / 180)) {
        LogDebug("landmarks: ", image.name, " not refitted: ",
                 complete ? StrCat("turned ", std::acos(std::clamp(facing, -1.0, 1.0)) * 180 / M_PI,
                                   " degrees from the face")
                          : std::string("landmarks behind the camera"));
        still_missing.push_back(image.name);
        continue;
      }
      const Eigen::AlignedBox2d b = bounds(projected);
      const double w = b.sizes().x(), side = ds * w;
      const cv::Rect box(static_cast<int>(b.center().x() + dx * w - side / 2),
                         static_cast<int>(b.center().y() + dy * w - side / 2),
                         static_cast<int>(side), static_cast<int>(side));
      if (box.x < 0 || box.y < 0 || box.x + box.width > camera.width ||
          box.y + box.height > camera.height) {
        LogDebug("landmarks: ", image.name, " not refitted: the face's box leaves the photo");
        still_missing.push_back(image.name);
        continue;
      }
      const Landmarks2D fitted = detector.Fit(ReadImage(JoinPath(images, image.name)), box);
      std::vector<double> d;
      for (int id = 27; id < kNumLandmarks; ++id) {
        if (by_id.count(id)) d.push_back((fitted[id] - projected[id]).norm());
      }
      std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
      LogDebug("landmarks: ", image.name, " fit median distance ", d[d.size() / 2], " px, face ",
               w, " px");
      if (d[d.size() / 2] > 0.1 * w) {
        still_missing.push_back(image.name);
        continue;
      }
      per_image[image.image_id] = fitted;
      summary.detected.push_back(image.name);
      summary.recovered.push_back(image.name);
      const std::string stem = FileStem(image.name);
      WriteLandmarks(fitted, JoinPath(o.workspace, "landmarks/" + stem + ".txt"));
      WriteFive(fitted, JoinPath(o.workspace, "landmarks5/" + stem + ".txt"));
    }
    summary.no_face = still_missing;
    if (!summary.recovered.empty()) {
      LogInfo("landmarks: ", summary.recovered.size(),
              " views without a detection were fitted from the 3D landmarks' projection");
      landmarks = TriangulateLandmarks(model, per_image, o.triangulation);
    }
  }
  if (!summary.no_face.empty()) {
    LogWarning("landmarks: no face in ", summary.no_face.size(), " of ", order.size(),
               " views (e.g. ", summary.no_face.front(), "); they are not used for landmarks");
  }
  if (landmarks.size() < 10) {
    ThrowError("landmarks: only ", landmarks.size(), " of 68 landmarks could be triangulated; ",
               "the cameras in sparse/ may not match the photos.");
  }
  double sum = 0;
  size_t n = 0;
  for (const auto& l : landmarks) sum += l.rms_px * l.rms_px * l.image_ids.size(), n += l.image_ids.size();
  summary.landmarks3d = static_cast<int>(landmarks.size());
  summary.rms_px = std::sqrt(sum / std::max<size_t>(n, 1));
  WriteLandmarks3D(landmarks, model, JoinPath(o.workspace, "landmarks3d.txt"));
  return summary;
}

void MaskStageOptions::Check() const {
  if (workspace.empty()) ThrowError("mask needs --workspace.");
  if (!(cheek_depth >= 0 && cheek_depth <= 1)) ThrowError("--cheek-depth must be 0 to 1.");
  if (!(model_forehead >= 0 && model_forehead <= 1)) ThrowError("--model-forehead must be 0 to 1.");
  if (!(max_yaw_deg > 0 && max_yaw_deg <= 90)) {
    ThrowError("The mask's maximum yaw must be 0 to 90 degrees.");
  }
  if (!(model_max_yaw_deg > 0 && model_max_yaw_deg <= 180)) {
    ThrowError("The model mask's maximum yaw must be 0 to 180 degrees.");
  }
  if (!IsModelRegionName(model_region)) {
    ThrowError("mask: --region must be face, face_narrow or head_and_neck, not '", model_region,
               "'.");
  }
  mask.Check();
}

namespace {

// The morphable model fitted to the 3D landmarks (landmarks only: the dense cloud does not
// exist yet), as a world mesh with a per-face flag for the face region.
struct ModelRegion {
  TriangleMesh mesh;
  std::vector<uint8_t> in_region;  // per face
  double landmark_rms_mm = 0;
  std::map<int, Eigen::Vector3d> landmarks;  // the fitted model's 68, world frame (if it has them)
};

ModelRegion FitModelRegion(const MaskStageOptions& o, const std::string& landmarks_path) {
  const MorphableModel model = LoadMorphableModel(o.model_path);
  std::string region = o.model_region;
  if (!model.regions.count(region)) {
    region = "face";
    if (model.regions.count(region)) {
      LogWarning("mask: the morphable model '", o.model_path, "' has no '", o.model_region,
                 "' region; its 'face' region masks the photos instead.");
    }
  }
  if (!model.regions.count(region)) {
    ThrowError("mask: the morphable model '", o.model_path, "' has no '", o.model_region,
               "' or 'face' region; pass a model with one or leave --model out.");
  }
  FitInput input;
  // Brows left out: the detector follows the hair's edge, which sits higher or lower on the
  // brow ridge from one person to the next, and they would move the forehead's boundary.
  for (const Landmark3D& l : ReadLandmarks3D(landmarks_path)) {
    if (l.id < 17 || l.id >= 27) input.landmarks.push_back(l);
  }
  FitOptions fit_options;
  fit_options.nonrigid = false;
  fit_options.region = region;
  FitResult fit;
  try {
    fit = FitMorphableModel(model, input, fit_options);
  } catch (const Error& e) {
    LogWarning("mask: the morphable model could not be fitted to the 3D landmarks (", e.what(),
               "); the masks come from the landmark hull");
    return {};
  }
  ModelRegion out;
  out.mesh = FittedWorldMesh(model, fit, /*refined=*/false);
  // Narrow face regions stop at mid-forehead; the skin test finds the hairline above it.
  const std::vector<uint8_t> forehead =
      ForeheadVertices(model, fit.refined_shape, o.model_forehead);
  const auto in = [&](int v) { return model.InRegion(region, v) || forehead[v]; };
  out.in_region.resize(model.faces.size());
  for (size_t f = 0; f < model.faces.size(); ++f) {
    const auto& t = model.faces[f];
    out.in_region[f] = in(t[0]) && in(t[1]) && in(t[2]);
  }
  out.landmark_rms_mm = 1000 * fit.landmark_rms * fit.world_from_model.scale;
  if (model.landmarks_ibug68.size() == static_cast<size_t>(kNumLandmarks)) {
    for (int id = 0; id < kNumLandmarks; ++id) {
      out.landmarks[id] = out.mesh.vertices[model.landmarks_ibug68[id]].cast<double>();
    }
  }
  return out;
}

}  // namespace

// Fewer triangulated landmarks leave the model's pose and the missing ones to guesswork.
constexpr size_t kMinLandmarksForModel = 40;

MaskSummary RunMaskStage(const MaskStageOptions& o) {
  o.Check();
  const SparseModel model =
      ReadSparseModel(o.sparse_dir.empty() ? JoinPath(o.workspace, "sparse") : o.sparse_dir);
  const std::string masks = o.out_dir.empty() ? JoinPath(o.workspace, "masks") : o.out_dir;
  CreateDirs(masks);
  // With 3D landmarks, every view's hull comes from their projection: consistent across
  // views, and available where the detector found nothing.
  std::map<int, Eigen::Vector3d> landmarks3d;
  const std::string lm3d = JoinPath(o.workspace, "landmarks3d.txt");
  if (FileExists(lm3d)) {
    for (const Landmark3D& l : ReadLandmarks3D(lm3d)) landmarks3d[l.id] = l.point;
  }
  Eigen::Vector3d center, forward;
  const size_t triangulated = landmarks3d.size();
  const bool oriented = FaceFrame(landmarks3d, &center, &forward);
  bool framed = oriented && triangulated == kNumLandmarks;
  MaskSummary summary;
  std::optional<ModelRegion> region_model;
  std::unique_ptr<Renderer> renderer;
  // Photos 20 degrees apart see some landmarks (a brow's end, the far jaw) in one view only:
  // the model fitted to the others places them. The frame's landmarks are among the others.
  if (!o.model_path.empty() && oriented && triangulated >= kMinLandmarksForModel) {
    region_model = FitModelRegion(o, lm3d);
    if (region_model->mesh.faces.empty()) {
      region_model.reset();
    } else if (!framed && region_model->landmarks.size() == kNumLandmarks) {
      for (const auto& [id, point] : region_model->landmarks) landmarks3d.emplace(id, point);
      framed = true;
      summary.landmarks_placed = static_cast<int>(kNumLandmarks - triangulated);
      LogInfo("mask: ", summary.landmarks_placed, " of the 68 landmarks were not triangulated; ",
              "the morphable model fitted to the others places them");
    }
  }
  if (region_model) {
    renderer = CreateRenderer(RendererType::kEmbree, region_model->mesh);
    summary.from_model = true;
    summary.model_landmark_rms_mm = region_model->landmark_rms_mm;
    LogInfo("mask: morphable model fitted to the 3D landmarks (RMS ", region_model->landmark_rms_mm,
            " mm); its face region masks every view");
  } else if (!o.model_path.empty() && !framed) {
    LogWarning("mask: only ", triangulated, " of the 68 landmarks were triangulated (",
               kMinLandmarksForModel, " are needed to place the others with the model); the ",
               "model is not used and the masks come from each view's detected landmarks");
  }
  Progress progress("masks", model.images.size());
  for (const auto& [id, image] : model.images) {
    const std::string stem = FileStem(image.name);
    const std::string lm = JoinPath(o.workspace, "landmarks/" + stem + ".txt");
    const cv::Mat photo = ReadImage(JoinPath(o.workspace, "images/" + image.name));
    cv::Mat mask(photo.size(), CV_8U, cv::Scalar(0));  // no face seen in this view
    const double facing = framed ? (image.ProjectionCenter() - center).normalized().dot(forward) : -1;
    const Camera& camera = model.CameraOf(image);
    if (region_model && facing >= std::cos(o.model_max_yaw_deg * M_PI / 180)) {
      const RenderResult r = renderer->Render(camera, image.cam_from_world);
      cv::Mat region(photo.size(), CV_8U, cv::Scalar(0));
      for (int y = 0; y < region.rows; ++y) {
        const int* face = r.face_id.ptr<int>(y);
        uint8_t* out = region.ptr<uint8_t>(y);
        for (int x = 0; x < region.cols; ++x) {
          if (face[x] >= 0 && region_model->in_region[face[x]]) out[x] = 255;
        }
      }
      const double width = (camera.Project(image.cam_from_world * landmarks3d.at(16)) -
                            camera.Project(image.cam_from_world * landmarks3d.at(0)))
                               .norm();
      mask = FaceMaskInRegion(photo, region, std::max(width, 20.0), o.mask);
      ++summary.written;
    } else if (framed && facing >= std::cos(o.max_yaw_deg * M_PI / 180)) {
      Landmarks2D projected;
      for (int l = 0; l < kNumLandmarks; ++l) {
        projected[l] = camera.Project(image.cam_from_world * landmarks3d.at(l));
      }
      // The jaw-line landmarks mark the face's outline seen from the front; the cheeks go on
      // round towards the ears behind it, and the forehead rises above the brows: oblique
      // views see both.
      std::vector<Eigen::Vector3d> extent3d;
      const double width = (landmarks3d.at(16) - landmarks3d.at(0)).norm();
      Eigen::Vector3d up = landmarks3d.at(27) - landmarks3d.at(8);
      const double height = up.norm();
      up = (up - up.dot(forward) * forward).normalized();
      const Eigen::Vector3d eye = image.ProjectionCenter();
      const auto near_side = [&](const Eigen::Vector3d& p, const Eigen::Vector3d& back) {
        Eigen::Vector3d outward = p - center;
        outward -= outward.dot(forward) * forward;
        return (eye - back).dot(outward) > 0;  // on the far side the outline is the silhouette
      };
      for (int l = 0; l < 17; ++l) {
        const Eigen::Vector3d& p = landmarks3d.at(l);
        const Eigen::Vector3d back = p - o.cheek_depth * width * forward;
        if (near_side(p, back)) extent3d.push_back(back);
      }
      for (int l = 17; l < 27; ++l) {
        const Eigen::Vector3d raised = landmarks3d.at(l) + o.mask.forehead_fraction * height * up;
        extent3d.push_back(raised);
        if (l == 17 || l == 26) {
          const Eigen::Vector3d back = raised - o.cheek_depth * width * forward;
          if (near_side(raised, back)) extent3d.push_back(back);
        }
      }
      std::vector<Eigen::Vector2d> extent;
      for (const Eigen::Vector3d& p : extent3d) {
        const Eigen::Vector3d pc = image.cam_from_world * p;
        if (pc.z() > 0) extent.push_back(camera.Project(pc));
      }
      mask = FaceMask(photo, projected, o.mask, extent);
      // In oblique views the detected jaw line follows the visible silhouette, which the
      // projected 3D contour (seen from the front) falls short of.
      if (FileExists(lm)) mask |= FaceMask(photo, ReadLandmarks(lm), o.mask);
      ++summary.written;
    } else if (FileExists(lm)) {
      mask = FaceMask(photo, ReadLandmarks(lm), o.mask);
      ++summary.written;
    }
    WriteImage(JoinPath(masks, stem + ".png"), mask);
    progress.Tick();
  }
  progress.Finish();
  if (summary.written == 0 && o.require_any) {
    ThrowError("mask: no landmarks in '", JoinPath(o.workspace, "landmarks"),
               "'; run 'facemvs landmarks' first.");
  }
  return summary;
}

}  // namespace facemvs
