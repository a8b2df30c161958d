#include "facemvs/mvs/depth_stage.h"

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <fstream>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "facemvs/core/camera_json.h"
#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/landmarks_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/progress.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/core/subject.h"
#include "facemvs/core/undistort.h"
#include "facemvs/mvs/view_alignment.h"
#include "patch_match_kernel.h"
#include "view_selection.h"

namespace facemvs {
namespace {

// An undistorted, possibly smaller, copy of each photo and its pinhole camera.
SparseModel Undistort(const SparseModel& model, const std::string& workspace, int max_size,
                      std::map<int, cv::Mat>* images) {
  SparseModel out = model;
  out.points3D.clear();
  for (auto& [id, image] : out.images) image.points2D.clear();
  for (auto& [id, camera] : out.cameras) camera = UndistortedCamera(model.cameras.at(id), max_size);
  const std::string dir = JoinPath(workspace, "dense/images");
  CreateDirs(dir);
  // A view per core: decoding and encoding the photos is most of it. The map's entries exist
  // before, so the workers only assign to them; the first failure in view order is reported.
  std::vector<std::pair<int, const Image*>> views;
  for (const auto& [id, image] : model.images) {
    views.emplace_back(id, &image);
    (*images)[id] = cv::Mat();
  }
  mvs_internal::ParallelForInOrder(static_cast<int>(views.size()), [&](int i) {
    const Image& image = *views[i].second;
    const std::string path = JoinPath(workspace, "images/" + image.name);
    if (!FileExists(path)) {
      ThrowError("depth: image '", path, "' listed in sparse/images.txt is missing; put the ",
                 "photo there or re-run sfm/import.");
    }
    const cv::Mat photo = ReadImage(path);
    const Camera& camera = model.CameraOf(image);
    if (photo.cols != camera.width || photo.rows != camera.height) {
      ThrowError("depth: image '", path, "' is ", photo.cols, "x", photo.rows,
                 " but its camera is ", camera.width, "x", camera.height, ".");
    }
    const cv::Mat undistorted = UndistortPhoto(photo, camera, out.CameraOf(image));
    WriteImage(JoinPath(dir, image.name), undistorted);
    images->at(views[i].first) = undistorted;
  });
  WriteSparseModelText(out, JoinPath(workspace, "dense/sparse"));
  return out;
}

// Where the subject is: a sphere around the sparse points that most cameras frame, or around
// the head from the 3D landmarks. Depth is wanted only on pixels whose ray meets it.
struct SubjectSphere {
  bool known = false;
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  double radius = 0;
  std::string source;
};

SubjectSphere FindSubjectSphere(const SparseModel& model, const std::string& workspace,
                                double margin) {
  // The sphere around points: their median, out to a percentile of their distances.
  const auto around = [](const std::vector<Eigen::Vector3d>& points, double percentile,
                         double scale, const std::string& source) {
    SubjectSphere sphere;
    if (points.size() < 20) return sphere;
    for (int k = 0; k < 3; ++k) {
      std::vector<double> c;
      for (const auto& p : points) c.push_back(p[k]);
      std::nth_element(c.begin(), c.begin() + c.size() / 2, c.end());
      sphere.center[k] = c[c.size() / 2];
    }
    std::vector<double> r;
    for (const auto& p : points) r.push_back((p - sphere.center).norm());
    std::sort(r.begin(), r.end());
    sphere.radius = scale * r[std::min(r.size() - 1, static_cast<size_t>(percentile * r.size()))];
    sphere.known = sphere.radius > 0;
    sphere.source = source;
    return sphere;
  };
  SubjectSphere from_points, from_landmarks;
  if (model.points3D.size() >= 50) {
    std::vector<Eigen::Vector3d> points;
    for (int64_t id : SubjectPointIds(model, SubjectOptions())) points.push_back(model.points3D.at(id).xyz);
    // The subject and what it stands on, not the whole table: the far tenth is left out.
    from_points = around(points, 0.9, 1.25 * (1 + margin), "sparse points");
  }
  const std::string lm = JoinPath(workspace, "landmarks3d.txt");
  if (FileExists(lm)) {
    std::vector<Eigen::Vector3d> points;
    for (const Landmark3D& l : ReadLandmarks3D(lm)) points.push_back(l.point);
    // Landmarks span the face; the head reaches about as far again behind it.
    from_landmarks = around(points, 1.0, 2.2 * (1 + margin), "3D landmarks");
  }
  // A face capture's sparse points may lie on the face alone: the larger sphere holds the head.
  if (from_landmarks.known && (!from_points.known || from_landmarks.radius > from_points.radius)) {
    return from_landmarks;
  }
  return from_points;
}

// The pixels of a view whose ray passes through the sphere (CV_8U, 255), and the depth range
// it spans; false when the view does not see it.
bool SphereInView(const SubjectSphere& sphere, const Camera& camera, const Image& image,
                  cv::Mat* mask, DepthRange* range) {
  const Eigen::Vector3d c = image.cam_from_world * sphere.center;
  if (c.z() <= 0) return false;
  const double r2 = sphere.radius * sphere.radius;
  const Eigen::Matrix3d k_inv = camera.CalibrationMatrix().inverse();
  *mask = cv::Mat(camera.height, camera.width, CV_8U, cv::Scalar(0));
  for (int y = 0; y < camera.height; ++y) {
    uint8_t* row = mask->ptr<uint8_t>(y);
    for (int x = 0; x < camera.width; ++x) {
      const Eigen::Vector3d ray = (k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1)).normalized();
      const double along = ray.dot(c);
      if (along > 0 && (c - along * ray).squaredNorm() <= r2) row[x] = 255;
    }
  }
  range->min_depth = std::max(0.05 * c.z(), c.z() - sphere.radius);
  range->max_depth = c.z() + sphere.radius;
  return cv::countNonZero(*mask) > 0;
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
        // Landmarks span the face; the head reaches a little further, in proportion to the
        // face's size (the model's unit need not be metres).
        std::sort(depths.begin(), depths.end());
        const double extent = depths.back() - depths.front();
        *source = "3D landmarks";
        return {std::max(0.05 * depths.front(), depths.front() - 0.6 * extent) * (1 - margin),
                (depths.back() + 1.0 * extent) * (1 + margin)};
      }
      depths.clear();
    }
  } else {
    std::sort(depths.begin(), depths.end());
    *source = "sparse points";
    const double lo = depths[depths.size() / 100], hi = depths[depths.size() * 99 / 100];
    return {lo * (1 - margin), hi * (1 + margin)};
  }
  // The camera arrangement: the point nearest to all optical axes is the subject.
  Eigen::Vector3d center, forward;
  if (!EstimateCaptureFrame(model, &center, &forward)) {
    ThrowError("depth: no depth range can be found for '", image.name,
               "': the model has no sparse points or 3D landmarks and the cameras do not look at a ",
               "common point; run sfm or landmarks first.");
  }
  const double z = (image.cam_from_world * center).z();
  if (z <= 0) {
    ThrowError("depth: the scene centre lies behind or too close to camera of '", image.name,
               "'; no depth range can be found.");
  }
  // Nothing known of the scene's size or unit: half to twice the distance.
  *source = "camera arrangement";
  return {0.5 * z * (1 - margin), 2 * z * (1 + margin)};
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

struct PlanInput {
  std::vector<int> sources;
  DepthRange range;
  cv::Mat mask;
};

// A view's planes from the quick pass moved into its corrected camera frame, each kept on its
// pixel's ray (where the moved plane meets it; `after` may have a refined focal length): where
// the full-size matching starts.
PatchMatchResult PlanesInCorrectedFrame(const Camera& before, const Camera& after,
                                        const PatchMatchResult& r, const Rigid3d& new_from_old) {
  PatchMatchResult out;
  out.raw_depth = cv::Mat(r.raw_depth.size(), CV_32F, cv::Scalar(0));
  out.raw_normal = cv::Mat(r.raw_depth.size(), CV_32FC3, cv::Scalar::all(0));
  const Eigen::Matrix3d k_inv = before.CalibrationMatrix().inverse();
  const Eigen::Matrix3d k_inv_after = after.CalibrationMatrix().inverse();
  const Eigen::Matrix3d rotation = new_from_old.rotation.toRotationMatrix();
  for (int y = 0; y < r.raw_depth.rows; ++y) {
    for (int x = 0; x < r.raw_depth.cols; ++x) {
      const float d = r.raw_depth.at<float>(y, x);
      if (!(d > 0)) continue;
      const cv::Vec3f nv = r.raw_normal.at<cv::Vec3f>(y, x);
      const Eigen::Vector3d ray = k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1);
      const Eigen::Vector3d n = rotation * Eigen::Vector3d(nv[0], nv[1], nv[2]);
      const Eigen::Vector3d ray_after = k_inv_after * Eigen::Vector3d(x + 0.5, y + 0.5, 1);
      const double denominator = n.dot(ray_after);
      if (!(denominator < -1e-6)) continue;
      const double depth = n.dot(new_from_old * Eigen::Vector3d(d * ray)) / denominator;
      if (!(depth > 0)) continue;
      out.raw_depth.at<float>(y, x) = static_cast<float>(depth);
      out.raw_normal.at<cv::Vec3f>(y, x) = cv::Vec3f(
          static_cast<float>(n.x()), static_cast<float>(n.y()), static_cast<float>(n.z()));
    }
  }
  return out;
}

// The alignment pass's PatchMatch: its own window (the full-size pass's step, no larger than
// the window), at most two levels, no geometric pass.
PatchMatchOptions QuickPassOptions(const DepthStageOptions& o) {
  PatchMatchOptions pm = o.patch_match;
  pm.window_radius = o.align_window_radius;
  pm.window_step = std::min(pm.window_step, pm.window_radius);
  pm.levels = std::min(pm.levels, 2);
  pm.geometric_iterations = 0;
  return pm;
}

// A quick photometric pass on small copies, its confident points per view, and the rigid
// corrections that align the views' points with each other: the subject's sway between shots
// and small camera errors, taken out before the full-size matching. `starts` gets each view's
// quick-pass planes in its corrected frame, for the full-size matching to start from.
ViewAlignmentSummary AlignBeforeMatching(const DepthStageOptions& o,
                                         const std::map<int, cv::Mat>& images,
                                         const std::map<int, PlanInput>& plans, SparseModel* model,
                                         PhotometricRefinementSummary* refinement,
                                         std::map<int, PatchMatchResult>* starts) {
  SparseModel small = *model;
  std::map<int, Rigid3d> quick_pass_poses;
  for (const auto& [id, image] : small.images) quick_pass_poses[id] = image.cam_from_world;
  std::map<int, cv::Mat> small_images;
  for (auto& [id, camera] : small.cameras) camera = UndistortedCamera(camera, o.align_max_size);
  for (const auto& [id, image] : model->images) {
    const Camera& c = small.CameraOf(small.images.at(id));
    cv::resize(images.at(id), small_images[id], cv::Size(c.width, c.height), 0, 0, cv::INTER_AREA);
  }
  const PatchMatchOptions pm = QuickPassOptions(o);
  std::map<int, cv::Mat> depths, normals;
  Progress progress("depth: alignment pass", plans.size());
  for (const auto& [id, plan] : plans) {
    cv::Mat mask;
    if (!plan.mask.empty()) {
      const Camera& c = small.CameraOf(small.images.at(id));
      cv::resize(plan.mask, mask, cv::Size(c.width, c.height), 0, 0, cv::INTER_NEAREST);
    }
    PatchMatchResult r =
        ComputePatchMatchDepth(small, small_images, id, plan.sources, plan.range, pm, mask);
    depths[id] = r.depth;
    normals[id] = r.normal;
    (*starts)[id].raw_depth = std::move(r.raw_depth);
    (*starts)[id].raw_normal = std::move(r.raw_normal);
    progress.Tick();
  }
  progress.Finish();
  const auto align_start = std::chrono::steady_clock::now();
  ConsistencyOptions consistency = o.consistency;
  consistency.min_consistent = 1;
  std::map<int, ViewCloud> clouds;
  std::map<int, CoarseView> coarse;
  for (const auto& [id, plan] : plans) {
    const cv::Mat kept = FilterConsistent(small, depths, id, plan.sources, consistency);
    coarse[id] = {kept, normals.at(id)};
    const Eigen::Matrix3d k_inv = small.CameraOf(small.images.at(id)).CalibrationMatrix().inverse();
    ViewCloud& cloud = clouds[id];
    for (int y = 0; y < kept.rows; ++y) {
      for (int x = 0; x < kept.cols; ++x) {
        const float d = kept.at<float>(y, x);
        const cv::Vec3f nv = normals.at(id).at<cv::Vec3f>(y, x);
        if (d <= 0 || nv[2] >= 0) continue;
        cloud.points.push_back(d * (k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1)));
        cloud.normals.push_back(Eigen::Vector3d(nv[0], nv[1], nv[2]).normalized());
      }
    }
  }
  const double consistency_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - align_start).count();
  ViewAlignmentSummary summary;
  const std::map<int, Rigid3d> corrections = AlignViews(*model, clouds, o.alignment, &summary);
  for (auto& [id, image] : model->images) {
    image.cam_from_world = image.cam_from_world * corrections.at(id).Inverse();
  }
  LogInfo("depth: views aligned to each other (", summary.aligned, " of ", summary.views, " by ",
          summary.points, " points; corrections median ", summary.rotation_median_deg, " deg, ",
          summary.translation_median, "; residual ", summary.residual_before, " -> ",
          summary.residual_after, "; ", consistency_seconds, " s consistency, ",
          std::chrono::duration<double>(std::chrono::steady_clock::now() - align_start).count() -
              consistency_seconds,
          " s alignment)");
  std::map<int, double> focal_scales;  // per camera, where the refinement corrected it
  if (o.refine_poses) {
    std::map<int, cv::Mat> gray;
    for (const auto& [id, plan] : plans) gray[id] = mvs_internal::ToGrayFloat(images.at(id));
    for (auto& [id, image] : small.images) {
      image.cam_from_world = model->images.at(id).cam_from_world;
    }
    const PhotometricRefinement refined =
        RefinePosesPhotometric(*model, gray, small, coarse, o.refinement, refinement);
    for (const auto& [id, pose] : refined.cam_from_world) {
      model->images.at(id).cam_from_world = pose;
    }
    // The images stay as they were resampled; only their focal length is read anew.
    focal_scales = refined.focal_scale;
    for (const auto& [camera, scale] : focal_scales) {
      ScaleFocalLength(scale, &model->cameras.at(camera));
      LogInfo("depth: camera ", camera, "'s focal length refined by ", 100 * (scale - 1),
              " % to ", model->cameras.at(camera).GetIntrinsics().fx, " px");
    }
    LogInfo("depth: poses refined photometrically (", refinement->refined, " of ",
            refinement->views, "; ", refinement->points, " points, ", refinement->observations,
            " matches, offsets median ", refinement->offset_median_px, " px, ",
            refinement->points_only_residual_px, " px by the points alone, ",
            refinement->agreeing, " views agree -> residual ",
            refinement->residual_median_px, " px; corrections median ",
            refinement->rotation_median_deg, " deg, ", refinement->translation_median, "; ",
            refinement->match_seconds, " s matching, ", refinement->adjust_seconds,
            " s adjusting)");
  }
  for (auto& [id, start] : *starts) {
    const Rigid3d new_from_old =
        model->images.at(id).cam_from_world * quick_pass_poses.at(id).Inverse();
    const Camera& before = small.CameraOf(small.images.at(id));
    Camera after = before;
    const auto scale = focal_scales.find(before.camera_id);
    if (scale != focal_scales.end()) ScaleFocalLength(scale->second, &after);
    start = PlanesInCorrectedFrame(before, after, start, new_from_old);
  }
  return summary;
}

}  // namespace

void DepthStageOptions::Check() const {
  if (workspace.empty()) ThrowError("depth needs --workspace.");
  if (max_image_size < 64) ThrowError("--max-image-size must be at least 64.");
  if (align_max_size < 64) ThrowError("--align-size must be at least 64.");
  // The window as the quick pass uses it: an 11 x 11 radius at step 1 is more samples than
  // the kernel holds.
  const PatchMatchOptions quick = QuickPassOptions(*this);
  const int side = 2 * (quick.window_radius / std::max(quick.window_step, 1)) + 1;
  if (align_window_radius < 1 || align_window_radius > 10 ||
      side * side > internal::kPmMaxSamples) {
    ThrowError("--align-window-radius must be 1 to 10, at most 5 steps of --window-step (at ",
               "most 121 samples).");
  }
  if (method != "patchmatch" && method != "sweep") {
    ThrowError("--method must be patchmatch or sweep, not '", method, "'.");
  }
  patch_match.Check();
  sweep.Check();
  consistency.Check();
  refinement.Check();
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
  SparseModel model = Undistort(original, o.workspace, o.max_image_size, &images);
  const std::string stereo = JoinPath(o.workspace, "dense/stereo");
  for (const char* d : {"depth_maps", "normal_maps", "confidence_maps"}) {
    CreateDirs(JoinPath(stereo, d));
  }
  const bool patch_match = o.method == "patchmatch";
  const double min_angle = patch_match ? o.patch_match.min_angle_deg : o.sweep.min_angle_deg;
  const double max_angle = patch_match ? o.patch_match.max_angle_deg : o.sweep.max_angle_deg;

  const SubjectSphere sphere = FindSubjectSphere(original, o.workspace, o.range_margin);
  if (sphere.known) {
    LogInfo("depth: the subject lies within ", sphere.radius, " of (", sphere.center.transpose(),
            ") by its ", sphere.source, "; pixels outside are not matched");
  }
  // Per view: sources, depth range and mask.
  struct Plan {
    std::vector<int> sources;
    DepthRange range;
    cv::Mat mask;
  };
  DepthStageSummary summary;
  std::map<int, Plan> plans;
  for (const auto& [id, image] : model.images) {
    Plan plan;
    std::string range_source;
    cv::Mat subject;
    if (sphere.known && o.use_subject &&
        SphereInView(sphere, model.CameraOf(image), image, &subject, &plan.range)) {
      range_source = "subject sphere from " + sphere.source;
    } else {
      subject.release();
      plan.range = RangeFor(original, image, o.workspace, o.range_margin, &range_source);
    }
    plan.sources = patch_match ? SelectPatchMatchSources(model, id,
                                                         std::sqrt(plan.range.min_depth *
                                                                   plan.range.max_depth),
                                                         o.patch_match)
                               : SelectSourceViews(model, id, o.sweep);
    if (plan.sources.empty()) {
      LogWarning("depth: ", image.name, " has no source view within ", min_angle, "-", max_angle,
                 " degrees; skipped");
      summary.skipped.push_back(image.name);
      continue;
    }
    summary.range_source = range_source;
    const std::string mask_path = JoinPath(o.workspace, "masks/" + FileStem(image.name) + ".png");
    if (o.use_masks && FileExists(mask_path)) {
      plan.mask = ReadGrayImage(mask_path);
      const cv::Size size = images.at(id).size();
      if (plan.mask.size() != size) cv::resize(plan.mask, plan.mask, size, 0, 0, cv::INTER_NEAREST);
    }
    if (!subject.empty()) plan.mask = plan.mask.empty() ? subject : (plan.mask & subject);
    plans[id] = plan;
  }
  if (plans.empty()) {
    ThrowError("depth: no view has a neighbour within ", min_angle, "-", max_angle,
               " degrees; the capture needs overlapping views.");
  }

  std::map<int, PatchMatchResult> starts;  // the alignment pass's planes, by view
  if (patch_match && o.align_views) {
    std::map<int, PlanInput> inputs;
    for (const auto& [id, plan] : plans) inputs[id] = {plan.sources, plan.range, plan.mask};
    summary.alignment =
        AlignBeforeMatching(o, images, inputs, &model, &summary.refinement, &starts);
  }
  std::map<int, cv::Mat> photometric, normals, confidence;
  std::map<int, std::vector<int>> sources;
  double evaluations = 0, sweep_seconds = 0;
  const bool geometric_pass = patch_match && o.patch_match.geometric_iterations > 0;
  Progress progress("depth", plans.size() * (geometric_pass ? 2 : 1));
  std::map<int, PatchMatchResult> first_pass;
  for (const auto& [id, plan] : plans) {
    const Image& image = model.images.at(id);
    const auto t0 = std::chrono::steady_clock::now();
    cv::Mat depth, cost;
    if (patch_match) {
      const auto start = starts.find(id);
      PatchMatchResult r = ComputePatchMatchDepth(model, images, id, plan.sources, plan.range,
                                                  o.patch_match, plan.mask, nullptr,
                                                  start == starts.end() ? nullptr : &start->second);
      if (start != starts.end()) starts.erase(start);
      evaluations += r.evaluations;
      depth = r.depth;
      cost = r.cost;
      normals[id] = r.normal;
      first_pass[id] = std::move(r);
    } else {
      DepthMapResult r = ComputeDepthMap(model, images, id, plan.sources, plan.range, o.sweep,
                                         plan.mask);
      evaluations += r.evaluations;
      depth = r.depth;
      cost = r.cost;
    }
    sweep_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    WriteDenseMapFile(depth, JoinPath(stereo, "depth_maps/" + image.name + ".photometric.bin"));
    cv::Mat c = 1.0f - cv::min(cost, 1.0f);
    c.setTo(0, depth == 0);
    confidence[id] = c;
    photometric[id] = depth;
    sources[id] = plan.sources;
    progress.Tick();
  }
  // The geometric pass: each view again, at full size, with the forward-backward error
  // against the others' photometric maps added to its costs.
  std::map<int, cv::Mat> refined = photometric;
  if (geometric_pass) {
    for (const auto& [id, plan] : plans) {
      const auto t0 = std::chrono::steady_clock::now();
      PatchMatchResult r = ComputePatchMatchDepth(model, images, id, plan.sources, plan.range,
                                                  o.patch_match, plan.mask, &photometric,
                                                  &first_pass.at(id));
      evaluations += r.evaluations;
      sweep_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      first_pass.erase(id);
      refined[id] = r.depth;
      normals[id] = r.normal;
      cv::Mat c = 1.0f - cv::min(r.cost, 1.0f);
      c.setTo(0, r.depth == 0);
      confidence[id] = c;
      progress.Tick();
    }
  }
  progress.Finish();
  // stereo_fusion names images by their index in the dense model's images file.
  std::map<int, int32_t> index_of;
  for (const auto& [id, image] : model.images) {
    index_of[id] = static_cast<int32_t>(index_of.size());
  }
  CreateDirs(JoinPath(stereo, "consistency_graphs"));
  // The consistency filter and the maps' files, a view per core (a second of one core on the
  // shared scan otherwise). Only const lookups of the shared maps in here.
  std::vector<int> ids;
  for (const auto& [id, depth] : refined) ids.push_back(id);
  std::vector<cv::Mat> kept(ids.size());
  mvs_internal::ParallelForInOrder(static_cast<int>(ids.size()), [&](int i) {
    const int id = ids[i];
    const Image& image = model.images.at(id);
    const auto path = [&](const char* dir, const char* suffix) {
      return JoinPath(stereo, std::string(dir) + "/" + image.name + suffix);
    };
    WriteDenseMapFile(confidence.at(id), path("confidence_maps", ".bin"));
    ConsistencyGraph graph;
    const cv::Mat geometric =
        FilterConsistent(model, refined, id, sources.at(id), o.consistency, &graph);
    for (size_t k = 0; k < graph.data.size(); k += 3 + graph.data[k + 2]) {
      for (int j = 0; j < graph.data[k + 2]; ++j) {
        graph.data[k + 3 + j] = index_of.at(graph.data[k + 3 + j]);
      }
    }
    WriteConsistencyGraphFile(graph, path("consistency_graphs", ".geometric.bin"));
    WriteDenseMapFile(geometric, path("depth_maps", ".geometric.bin"));
    cv::Mat geometric_normals, photometric_normals;
    if (patch_match) {
      geometric_normals = normals.at(id).clone();
      geometric_normals.setTo(cv::Scalar::all(0), geometric == 0);
      photometric_normals = normals.at(id);
    } else {
      geometric_normals = NormalsFromDepth(model.CameraOf(image), geometric);
      photometric_normals = NormalsFromDepth(model.CameraOf(image), refined.at(id));
    }
    WriteDenseMapFile(geometric_normals, path("normal_maps", ".geometric.bin"));
    WriteDenseMapFile(photometric_normals, path("normal_maps", ".photometric.bin"));
    kept[i] = geometric;
  });
  std::string patch_text, fusion_text;
  std::map<int, cv::Mat> geometric_maps;
  for (size_t i = 0; i < ids.size(); ++i) {
    const Image& image = model.images.at(ids[i]);
    geometric_maps[ids[i]] = kept[i];
    patch_text += image.name + "\n";
    std::string names;
    for (int s : sources.at(ids[i])) names += (names.empty() ? "" : ", ") + model.images.at(s).name;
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
