#include "facemvs/face/landmarks.h"

#include <ceres/ceres.h>
#include <dlib/image_processing.h>
#include <dlib/image_processing/frontal_face_detector.h>
#include <dlib/opencv.h>

#include <Eigen/Dense>
#include <cmath>
#include <fstream>
#include <locale>
#include <mutex>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {

struct LandmarkDetector::Impl {
  LandmarkDetectorOptions options;
  dlib::frontal_face_detector detector;
  dlib::shape_predictor predictor;
  mutable std::mutex mutex;  // dlib's detector keeps scratch state
};

void LandmarkDetectorOptions::Check() const {
  if (max_upsample < 0 || max_upsample > 3) ThrowError("max_upsample must be 0 to 3.");
  if (!(box_jitter >= 0 && box_jitter <= 0.2)) ThrowError("box_jitter must be 0 to 0.2.");
  if (upsample_below_px < 0) ThrowError("upsample_below_px must be >= 0.");
  if (detect_max_side_px < 160) ThrowError("detect_max_side_px must be >= 160.");
}

namespace {

// iBUG 68: the id each landmark takes in the mirrored face.
const std::array<int, kNumLandmarks>& MirroredIds() {
  static const std::array<int, kNumLandmarks> ids = [] {
    std::array<int, kNumLandmarks> m{};
    for (int i = 0; i < kNumLandmarks; ++i) m[i] = i;
    const auto swap = [&m](int a, int b) { m[a] = b, m[b] = a; };
    for (int i = 0; i < 8; ++i) swap(i, 16 - i);             // jaw
    for (int i = 0; i < 5; ++i) swap(17 + i, 26 - i);        // brows
    swap(31, 35), swap(32, 34);                              // nostrils
    swap(36, 45), swap(37, 44), swap(38, 43), swap(39, 42);  // eyes
    swap(40, 47), swap(41, 46);
    swap(48, 54), swap(49, 53), swap(50, 52), swap(55, 59), swap(56, 58);  // outer lips
    swap(60, 64), swap(61, 63), swap(65, 67);                              // inner lips
    return m;
  }();
  return ids;
}

}  // namespace

LandmarkDetector::LandmarkDetector(const LandmarkDetectorOptions& options)
    : impl_(std::make_unique<Impl>()) {
  options.Check();
  impl_->options = options;
  if (!FileExists(options.predictor_path)) {
    ThrowError("dlib's landmark model '", options.predictor_path,
               "' is missing; install the Debian package libdlib-data (scripts/setup.sh) or pass ",
               "--predictor.");
  }
  try {
    dlib::deserialize(options.predictor_path) >> impl_->predictor;
  } catch (const std::exception&) {
    ThrowError("dlib's landmark model '", options.predictor_path,
               "' cannot be read (corrupt file); reinstall libdlib-data.");
  }
  impl_->detector = dlib::get_frontal_face_detector();
}

LandmarkDetector::~LandmarkDetector() = default;

std::vector<FaceDetection> LandmarkDetector::Detect(const cv::Mat& bgr) const {
  FACEMVS_CHECK(bgr.type() == CV_8UC3);
  const LandmarkDetectorOptions& o = impl_->options;
  dlib::frontal_face_detector detector;
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    detector = impl_->detector;  // a copy per call: safe across threads
  }
  const auto to_rect = [](const dlib::rectangle& b, double scale, cv::Point offset) {
    const dlib::rectangle r(static_cast<long>(b.left() / scale), static_cast<long>(b.top() / scale),
                            static_cast<long>(b.right() / scale),
                            static_cast<long>(b.bottom() / scale));
    return cv::Rect(static_cast<int>(r.left()) + offset.x, static_cast<int>(r.top()) + offset.y,
                    static_cast<int>(r.width()), static_cast<int>(r.height()));
  };
  cv::Mat small = bgr;
  double scale = 1;  // search pixels per photo pixel
  const int side = std::max(bgr.cols, bgr.rows);
  if (side > o.detect_max_side_px) {
    scale = static_cast<double>(o.detect_max_side_px) / side;
    cv::resize(bgr, small, cv::Size(), scale, scale, cv::INTER_AREA);
  }
  const dlib::cv_image<dlib::bgr_pixel> image(small);
  std::vector<dlib::rectangle> found = detector(image);
  const int levels = std::min(bgr.cols, bgr.rows) < o.upsample_below_px ? o.max_upsample : 0;
  double search_scale = scale;
  dlib::array2d<dlib::bgr_pixel> up;
  for (int level = 1; found.empty() && level <= levels; ++level) {
    dlib::assign_image(up, image);
    for (int i = 0; i < level; ++i) dlib::pyramid_up(up);
    search_scale = scale * std::pow(2.0, level);
    found = detector(up);
  }
  std::vector<cv::Rect> boxes;
  for (const dlib::rectangle& b : found) boxes.push_back(to_rect(b, search_scale, {0, 0}));
  if (scale < 1) {
    // The box again at full size, in a crop around it: the shape predictor is sensitive to the
    // box, and the search pyramid's steps fall elsewhere on the smaller copy (a box 4 % larger
    // moved the landmarks by 0.8 px).
    for (cv::Rect& box : boxes) {
      const cv::Rect crop =
          cv::Rect(box.x - box.width, box.y - box.height, 3 * box.width, 3 * box.height) &
          cv::Rect(0, 0, bgr.cols, bgr.rows);
      const cv::Mat region = bgr(crop).clone();
      const dlib::cv_image<dlib::bgr_pixel> view(region);
      double best = 0;
      for (const dlib::rectangle& b : detector(view)) {
        const cv::Rect r = to_rect(b, 1, crop.tl());
        const double overlap = static_cast<double>((r & box).area()) / (r | box).area();
        if (overlap > std::max(best, 0.5)) best = overlap, box = r;
      }
    }
  }
  std::vector<FaceDetection> faces;
  for (const cv::Rect& box : boxes) {
    FaceDetection face;
    face.box = box;
    face.points = Fit(bgr, face.box);
    faces.push_back(face);
  }
  std::sort(faces.begin(), faces.end(),
            [](const FaceDetection& a, const FaceDetection& b) { return a.box.area() > b.box.area(); });
  return faces;
}

Landmarks2D LandmarkDetector::Fit(const cv::Mat& bgr, const cv::Rect& box) const {
  FACEMVS_CHECK(bgr.type() == CV_8UC3);
  const LandmarkDetectorOptions& o = impl_->options;
  cv::Mat flipped;
  if (o.mirror) cv::flip(bgr, flipped, 1);
  const dlib::cv_image<dlib::bgr_pixel> image(bgr);
  Landmarks2D sum;
  for (auto& p : sum) p.setZero();
  int fits = 0;
  // The box as given, then shifted along each axis and scaled (the detector's own spread).
  const double j = o.box_jitter;
  std::vector<std::array<double, 3>> boxes = {{0, 0, 1}};
  if (j > 0)
    boxes.insert(boxes.end(),
                 {{j, 0, 1}, {-j, 0, 1}, {0, j, 1}, {0, -j, 1}, {0, 0, 1 + j}, {0, 0, 1 - j}});
  const auto rect = [&box](const std::array<double, 3>& b, double left) {
    const double w = box.width * b[2], h = box.height * b[2];
    const double cx = left + 0.5 * box.width + b[0] * box.width;
    const double cy = box.y + 0.5 * box.height + b[1] * box.height;
    const auto r = [](double v) { return static_cast<long>(std::lround(v)); };
    return dlib::rectangle(r(cx - 0.5 * w), r(cy - 0.5 * h), r(cx + 0.5 * w) - 1,
                           r(cy + 0.5 * h) - 1);
  };
  for (const auto& b : boxes) {
    const dlib::full_object_detection shape = impl_->predictor(image, rect(b, box.x));
    for (int i = 0; i < kNumLandmarks; ++i) {
      sum[i] += Eigen::Vector2d(shape.part(i).x() + 0.5, shape.part(i).y() + 0.5);
    }
    ++fits;
    if (!o.mirror) continue;
    // Mirrored: x -> width - x in the pixel-centre convention; the box mirrored likewise.
    const dlib::cv_image<dlib::bgr_pixel> mirror_image(flipped);
    const dlib::full_object_detection m =
        impl_->predictor(mirror_image, rect({-b[0], b[1], b[2]}, bgr.cols - box.x - box.width));
    for (int i = 0; i < kNumLandmarks; ++i) {
      sum[MirroredIds()[i]] +=
          Eigen::Vector2d(bgr.cols - (m.part(i).x() + 0.5), m.part(i).y() + 0.5);
    }
    ++fits;
  }
  for (auto& p : sum) p /= fits;
  return sum;
}

std::array<Eigen::Vector2d, 5> FivePoints(const Landmarks2D& p) {
  Eigen::Vector2d left = Eigen::Vector2d::Zero(), right = Eigen::Vector2d::Zero();
  for (int i = 36; i < 42; ++i) left += p[i] / 6;
  for (int i = 42; i < 48; ++i) right += p[i] / 6;
  return {left, right, p[30], p[48], p[54]};
}

namespace {

// Reprojection of a 3D point through the full camera model (OpenCV distortion).
struct ReprojectionCost {
  ReprojectionCost(const Camera& camera, const Rigid3d& cam_from_world, const Eigen::Vector2d& xy)
      : k(camera.GetIntrinsics()), r(cam_from_world.rotation.toRotationMatrix()),
        t(cam_from_world.translation), observed(xy) {}

  template <typename T>
  bool operator()(const T* const point, T* residual) const {
    const Eigen::Matrix<T, 3, 1> p(point[0], point[1], point[2]);
    const Eigen::Matrix<T, 3, 1> pc = r.cast<T>() * p + t.cast<T>();
    const T x = pc[0] / pc[2], y = pc[1] / pc[2];
    const T r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
    const T radial = (T(1) + T(k.k1) * r2 + T(k.k2) * r4 + T(k.k3) * r6) /
                     (T(1) + T(k.k4) * r2 + T(k.k5) * r4 + T(k.k6) * r6);
    const T xd = x * radial + T(2 * k.p1) * x * y + T(k.p2) * (r2 + T(2) * x * x);
    const T yd = y * radial + T(k.p1) * (r2 + T(2) * y * y) + T(2 * k.p2) * x * y;
    residual[0] = T(k.fx) * xd + T(k.cx) - T(observed.x());
    residual[1] = T(k.fy) * yd + T(k.cy) - T(observed.y());
    return true;
  }
  static ceres::CostFunction* Create(const Camera& camera, const Rigid3d& cam_from_world,
                                     const Eigen::Vector2d& xy) {
    return new ceres::AutoDiffCostFunction<ReprojectionCost, 2, 3>(
        new ReprojectionCost(camera, cam_from_world, xy));
  }

  Intrinsics k;
  Eigen::Matrix3d r;
  Eigen::Vector3d t;
  Eigen::Vector2d observed;
};

struct Observation {
  int image_id;
  const Camera* camera;
  Rigid3d cam_from_world;
  Eigen::Vector2d xy;
  Eigen::Vector2d normalized;  // undistorted
};

double Reprojection(const Observation& o, const Eigen::Vector3d& p) {
  const Eigen::Vector3d pc = o.cam_from_world * p;
  if (pc.z() <= 0) return 1e9;
  return (o.camera->Project(pc) - o.xy).norm();
}

// RANSAC over pairs, then refinement over the inliers.
bool TriangulateOne(const std::vector<Observation>& obs, const TriangulationOptions& options,
                    Landmark3D* out) {
  if (static_cast<int>(obs.size()) < options.min_views) return false;
  Eigen::Vector3d best = Eigen::Vector3d::Zero();
  int best_inliers = 0;
  double best_error = 1e18;
  for (size_t i = 0; i < obs.size(); ++i) {
    for (size_t j = i + 1; j < obs.size(); ++j) {
      Eigen::Vector3d p;
      if (!TriangulatePoint(obs[i].cam_from_world, obs[i].normalized, obs[j].cam_from_world,
                            obs[j].normalized, &p)) {
        continue;
      }
      int inliers = 0;
      double error = 0;
      for (const Observation& o : obs) {
        const double e = Reprojection(o, p);
        if (e < options.inlier_px) ++inliers, error += e * e;
      }
      if (inliers > best_inliers || (inliers == best_inliers && error < best_error)) {
        best = p, best_inliers = inliers, best_error = error;
      }
    }
  }
  if (best_inliers < options.min_views) return false;
  double point[3] = {best.x(), best.y(), best.z()};
  for (int round = 0; round < 2; ++round) {
    ceres::Problem problem;
    int used = 0;
    for (const Observation& o : obs) {
      if (Reprojection(o, Eigen::Vector3d(point[0], point[1], point[2])) >= options.inlier_px) continue;
      problem.AddResidualBlock(ReprojectionCost::Create(*o.camera, o.cam_from_world, o.xy),
                               new ceres::HuberLoss(2.0), point);
      ++used;
    }
    if (used < options.min_views) return false;
    ceres::Solver::Options solver;
    solver.linear_solver_type = ceres::DENSE_QR;
    solver.max_num_iterations = 50;
    ceres::Solver::Summary summary;
    ceres::Solve(solver, &problem, &summary);
  }
  out->point = Eigen::Vector3d(point[0], point[1], point[2]);
  out->image_ids.clear();
  double sum = 0;
  for (const Observation& o : obs) {
    const double e = Reprojection(o, out->point);
    if (e < options.inlier_px) out->image_ids.push_back(o.image_id), sum += e * e;
  }
  if (static_cast<int>(out->image_ids.size()) < options.min_views) return false;
  out->rms_px = std::sqrt(sum / out->image_ids.size());
  return true;
}

}  // namespace

void TriangulationOptions::Check() const {
  if (!(inlier_px > 0)) ThrowError("The landmark inlier threshold must be positive.");
  if (min_views < 2) ThrowError("Triangulation needs at least 2 views per landmark.");
}

std::vector<Landmark3D> TriangulateLandmarks(const SparseModel& model,
                                             const std::map<int, Landmarks2D>& per_image,
                                             const TriangulationOptions& options) {
  options.Check();
  const auto observations = [&](int id, const std::function<bool(int)>& keep_image) {
    std::vector<Observation> obs;
    for (const auto& [image_id, points] : per_image) {
      if (!keep_image(image_id)) continue;
      const Image& image = model.images.at(image_id);
      const Camera& camera = model.CameraOf(image);
      obs.push_back({image_id, &camera, image.cam_from_world, points[id],
                     camera.CamFromImg(points[id])});
    }
    return obs;
  };
  // First pass over every view for the face's direction (eyes, mouth, nose).
  std::map<int, Eigen::Vector3d> inner;
  for (int id = 17; id < kNumLandmarks; ++id) {
    Landmark3D l;
    if (TriangulateOne(observations(id, [](int) { return true; }), options, &l)) inner[id] = l.point;
  }
  Eigen::Vector3d center, forward;
  const bool framed = FaceFrame(inner, &center, &forward);
  // The detector's points drift in oblique views (and the jaw line follows the silhouette):
  // views beyond max_yaw_deg are left out, beyond contour_max_yaw_deg for points 0-16.
  const auto within = [&](double max_deg) -> std::function<bool(int)> {
    if (!framed) return [](int) { return true; };
    const double max_cos = std::cos(max_deg * M_PI / 180);
    return [&model, forward, center, max_cos](int image_id) {
      const Eigen::Vector3d to_camera =
          (model.images.at(image_id).ProjectionCenter() - center).normalized();
      return to_camera.dot(forward) >= max_cos;
    };
  };
  const std::function<bool(int)> frontal = within(options.max_yaw_deg);
  const std::function<bool(int)> contour = within(options.contour_max_yaw_deg);
  std::vector<Landmark3D> result;
  for (int id = 0; id < kNumLandmarks; ++id) {
    Landmark3D l;
    l.id = id;
    const auto& keep = id < 17 ? contour : frontal;
    if (TriangulateOne(observations(id, keep), options, &l) ||
        TriangulateOne(observations(id, [](int) { return true; }), options, &l)) {
      result.push_back(l);
    }
  }
  std::sort(result.begin(), result.end(),
            [](const Landmark3D& a, const Landmark3D& b) { return a.id < b.id; });
  return result;
}

bool FaceFrame(const std::map<int, Eigen::Vector3d>& l, Eigen::Vector3d* center,
               Eigen::Vector3d* forward) {
  for (int id : {30, 36, 45, 48, 54}) {
    if (!l.count(id)) return false;
  }
  const Eigen::Vector3d eyes = 0.5 * (l.at(36) + l.at(45));
  const Eigen::Vector3d mouth = 0.5 * (l.at(48) + l.at(54));
  *forward = (l.at(45) - l.at(36)).cross(mouth - eyes).normalized();
  *center = 0.5 * (eyes + mouth);
  if ((l.at(30) - *center).dot(*forward) < 0) *forward = -*forward;
  return true;
}

}  // namespace facemvs
