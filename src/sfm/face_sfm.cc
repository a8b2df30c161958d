#include "facemvs/sfm/face_sfm.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <tuple>

#include "face_sfm_costs.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/point_grid.h"
#include "facemvs/core/progress.h"
#include "facemvs/morph/morphable_model.h"
#include "facemvs/sfm/sfm.h"
#include "matching.h"
#include "union_find.h"

namespace facemvs {

void FaceSfmOptions::Check() const {
  if (model_path.empty()) {
    ThrowError(
        "Face-aware camera recovery needs a morphable model (--model FILE.h5, or leave it "
        "out for the shipped model).");
  }
  detector.Check();
  if (!(focal_guess > 0.2 && focal_guess < 10)) ThrowError("--focal-guess must be 0.2 to 10.");
  if (identity_modes < 0 || expression_modes < 0) ThrowError("Model modes must not be negative.");
  if (!(landmark_sigma_px > 0 && landmark_offset_sigma_m > 0)) {
    ThrowError("Landmark noise levels must be positive.");
  }
  if (!(ratio > 0 && ratio < 1)) ThrowError("The SIFT ratio must be in (0, 1).");
  if (!(epipolar_px > 0 && max_reprojection_px > 0))
    ThrowError("Pixel thresholds must be positive.");
  if (max_features < 100) ThrowError("At least 100 SIFT features per view are needed.");
  if (!(register_share >= 0 && register_share <= 1)) {
    ThrowError("The share of the best-seen view's points a view registers by must be 0 to 1.");
  }
  if (!(landmark_init_max_yaw_deg >= 0 && landmark_init_max_yaw_deg <= 180)) {
    ThrowError("The largest yaw a view starts from its landmarks at must be 0 to 180 degrees.");
  }
  if (!(landmark_check_max_deg > 0 && landmark_check_max_deg <= 180)) {
    ThrowError("The landmark poses' agreement with the features must be 0 to 180 degrees.");
  }
  CheckExpression();
}

void FaceSfmOptions::CheckExpression() const {
  if (!(expression_change >= 0 && expression_change <= 1)) {
    ThrowError("--expression-change must be 0 to 1 (model standard deviations between shots), not ",
               expression_change, ".");
  }
  if (!(min_expression_gain >= 0 && min_expression_gain <= 1)) {
    ThrowError("--min-expression-gain must be 0 to 1 (a share of the adjustment's cost), not ",
               min_expression_gain, ".");
  }
}

namespace {

// Compile-time sizes of the coefficient blocks (autodiff); a model with fewer modes pads with
// zero columns, whose coefficients the prior keeps at zero.
constexpr int kIdentity = 40;
using sfm_internal::DeformedReprojectionCost;
using sfm_internal::kExpression;
using sfm_internal::Pinhole;
using sfm_internal::ReprojectionCost;
// A feature point this close to the fitted face's nearest vertex lies on the face.
constexpr double kFaceSurfaceRadiusM = 0.01;

struct View {
  std::string name;
  bool has_landmarks = false;
  Landmarks2D landmarks;                  // undistorted pixels
  std::vector<Eigen::Vector2d> features;  // undistorted pixels
  std::vector<Eigen::Vector2d> raw;       // as detected (the written model's points2D)
  // A photo of another size is worked on resized to the camera's: photo pixels per camera
  // pixel, and the photo's size.
  double to_photo = 1;
  int photo_width = 0, photo_height = 0;
  cv::Mat descriptors;
  std::vector<cv::Vec3b> colors;
  bool registered = false;
  double pose[6] = {0, 0, 0, 0, 0, 0};  // angle-axis, translation: cam_from_world
  // This shot's change of the model's expression coefficients (standardised).
  std::array<double, kExpression> expression{};
  std::string source;
  // A turned view's pose from its landmarks, used only if its features cannot place it.
  bool landmark_pose_deferred = false;
  double landmark_pose[6] = {0, 0, 0, 0, 0, 0};

  Rigid3d CamFromWorld() const {
    const Eigen::Vector3d aa(pose[0], pose[1], pose[2]);
    const double angle = aa.norm();
    return {angle > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, aa / angle))
                      : Eigen::Quaterniond::Identity(),
            Eigen::Vector3d(pose[3], pose[4], pose[5])};
  }
  Eigen::Vector3d Center() const {
    double r[3] = {-pose[0], -pose[1], -pose[2]}, t[3] = {pose[3], pose[4], pose[5]}, c[3];
    ceres::AngleAxisRotatePoint(r, t, c);
    return -Eigen::Vector3d(c[0], c[1], c[2]);
  }
  Eigen::Vector3d ToCamera(const Eigen::Vector3d& p) const {
    double in[3] = {p.x(), p.y(), p.z()}, out[3];
    ceres::AngleAxisRotatePoint(pose, in, out);
    return Eigen::Vector3d(out[0] + pose[3], out[1] + pose[4], out[2] + pose[5]);
  }
};

// A 3D landmark near the model's landmark vertex for the current coefficients.
struct LandmarkPriorCost {
  LandmarkPriorCost(const Eigen::Vector3d& mean, const Eigen::Matrix<double, 3, kIdentity>& id,
                    const Eigen::Matrix<double, 3, kExpression>& ex, double sigma)
      : mean(mean), id(id), ex(ex), sigma(sigma) {}
  template <typename T>
  bool operator()(const T* point, const T* alpha, const T* beta, T* r) const {
    for (int i = 0; i < 3; ++i) {
      T v = T(mean[i]);
      for (int k = 0; k < kIdentity; ++k) v += T(id(i, k)) * alpha[k];
      for (int k = 0; k < kExpression; ++k) v += T(ex(i, k)) * beta[k];
      r[i] = (point[i] - v) / T(sigma);
    }
    return true;
  }
  static ceres::CostFunction* Create(const Eigen::Vector3d& mean,
                                     const Eigen::Matrix<double, 3, kIdentity>& id,
                                     const Eigen::Matrix<double, 3, kExpression>& ex,
                                     double sigma) {
    return new ceres::AutoDiffCostFunction<LandmarkPriorCost, 3, 3, kIdentity, kExpression>(
        new LandmarkPriorCost(mean, id, ex, sigma));
  }
  Eigen::Vector3d mean;
  Eigen::Matrix<double, 3, kIdentity> id;
  Eigen::Matrix<double, 3, kExpression> ex;
  double sigma;
};

// Standardised coefficients ~ N(0, 1).
template <int N>
struct CoefficientPrior {
  explicit CoefficientPrior(double sigma) : sigma(sigma) {}
  template <typename T>
  bool operator()(const T* c, T* r) const {
    for (int k = 0; k < N; ++k) r[k] = c[k] / T(sigma);
    return true;
  }
  // ~ N(0, sigma^2) each: 1 for the model's coefficients, less for a shot's change of them.
  static ceres::CostFunction* Create(double sigma = 1) {
    return new ceres::AutoDiffCostFunction<CoefficientPrior, N, N>(new CoefficientPrior(sigma));
  }
  double sigma;
};

struct FaceLandmarkModel {
  std::array<Eigen::Vector3d, kNumLandmarks> mean;
  std::array<Eigen::Matrix<double, 3, kIdentity>, kNumLandmarks> identity;
  std::array<Eigen::Matrix<double, 3, kExpression>, kNumLandmarks> expression;
  // The face's vertices (the model's "face" region, or all), 3V rows: mean and scaled bases
  // as above, for the points the features triangulate.
  Eigen::VectorXf surface_mean;
  Eigen::MatrixXf surface_identity, surface_expression;
};

FaceLandmarkModel LoadLandmarkModel(const FaceSfmOptions& o) {
  const MorphableModel model = LoadMorphableModel(o.model_path);
  if (model.landmarks_ibug68.size() != kNumLandmarks) {
    ThrowError("The morphable model '", o.model_path,
               "' has no landmarks/ibug68 list; face-aware camera recovery needs one.");
  }
  FaceLandmarkModel m;
  const int k_id = std::min({o.identity_modes, kIdentity, model.NumIdentityModes()});
  const int k_ex = std::min({o.expression_modes, kExpression, model.NumExpressionModes()});
  for (int l = 0; l < kNumLandmarks; ++l) {
    const int v = model.landmarks_ibug68[l];
    m.identity[l].setZero();
    m.expression[l].setZero();
    for (int i = 0; i < 3; ++i) {
      const int row = 3 * v + i;
      m.mean[l][i] = model.shape_mean[row] +
                     (model.expression_mean.size() ? model.expression_mean[row] : 0.0f);
      for (int k = 0; k < k_id; ++k) {
        m.identity[l](i, k) = model.shape_basis(row, k) * std::sqrt(model.shape_variance[k]);
      }
      for (int k = 0; k < k_ex; ++k) {
        m.expression[l](i, k) =
            model.expression_basis(row, k) * std::sqrt(model.expression_variance[k]);
      }
    }
  }
  int first = 0, last = model.NumVertices();
  if (model.regions.count("face")) std::tie(first, last) = model.regions.at("face");
  const int n = last - first;
  m.surface_mean = model.shape_mean.segment(3 * first, 3 * n);
  if (model.expression_mean.size())
    m.surface_mean += model.expression_mean.segment(3 * first, 3 * n);
  m.surface_identity = Eigen::MatrixXf::Zero(3 * n, kIdentity);
  m.surface_expression = Eigen::MatrixXf::Zero(3 * n, kExpression);
  for (int k = 0; k < k_id; ++k) {
    m.surface_identity.col(k) =
        model.shape_basis.col(k).segment(3 * first, 3 * n) * std::sqrt(model.shape_variance[k]);
  }
  for (int k = 0; k < k_ex; ++k) {
    m.surface_expression.col(k) = model.expression_basis.col(k).segment(3 * first, 3 * n) *
                                  std::sqrt(model.expression_variance[k]);
  }
  return m;
}

struct Track {
  std::vector<std::pair<int, int>> observations;  // (view, feature)
  bool triangulated = false;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
};

class FaceSfm {
 public:
  FaceSfm(const FaceSfmOptions& o, const Camera& camera) : o_(o), camera_(camera) {
    const Intrinsics k = camera.GetIntrinsics();
    k_ = {k.fx, k.fy, k.cx, k.cy};
    model_ = LoadLandmarkModel(o);
    alpha_.fill(0);
    beta_.fill(0);
    for (int l = 0; l < kNumLandmarks; ++l) {
      for (int i = 0; i < 3; ++i) landmarks3d_[l][i] = model_.mean[l][i];
    }
  }

  // resizable: photos of another size but the camera's aspect ratio are resized to it (an
  // uncalibrated pinhole scales with the photo); otherwise they are refused.
  void LoadViews(const std::string& dir, const std::vector<std::string>& names,
                 const std::map<std::string, Landmarks2D>* given, bool resizable) {
    std::unique_ptr<LandmarkDetector> detector;
    if (!given) detector = std::make_unique<LandmarkDetector>(o_.detector);
    views_.resize(names.size());
    std::vector<std::string> errors(names.size());
    Progress progress("face sfm: landmarks and features", names.size());
    cv::parallel_for_(cv::Range(0, static_cast<int>(names.size())), [&](const cv::Range& range) {
      for (int i = range.start; i < range.end; ++i) {
        View& v = views_[i];
        v.name = names[i];
        cv::Mat bgr;
        try {
          bgr = ReadImage(JoinPath(dir, names[i]));
        } catch (const Error& e) {
          errors[i] = e.what();
          continue;
        }
        v.photo_width = bgr.cols, v.photo_height = bgr.rows;
        if (bgr.cols != camera_.width || bgr.rows != camera_.height) {
          const double aspect = static_cast<double>(bgr.cols) / bgr.rows;
          const double camera_aspect = static_cast<double>(camera_.width) / camera_.height;
          if (!resizable || std::abs(aspect / camera_aspect - 1) > 0.01) {
            errors[i] = StrCat("sfm: '", JoinPath(dir, names[i]), "' is ", bgr.cols, "x", bgr.rows,
                               " but the camera is ", camera_.width, "x", camera_.height,
                               resizable ? "; photos of another aspect ratio need cropping alike."
                                         : "; one calibration needs photos of one size.");
            continue;
          }
          v.to_photo = static_cast<double>(bgr.cols) / camera_.width;
          cv::resize(bgr, bgr, cv::Size(camera_.width, camera_.height), 0, 0,
                     v.to_photo > 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
        }
        std::vector<FaceDetection> faces;
        if (detector) {
          faces = detector->Detect(bgr);
        } else if (given->count(v.name)) {
          FaceDetection face;
          face.points = given->at(v.name);
          for (auto& p : face.points) p /= v.to_photo;
          Eigen::AlignedBox2d box;
          for (const auto& p : face.points) box.extend(p);
          face.box = cv::Rect(cvRound(box.min().x()), cvRound(box.min().y()),
                              cvRound(box.sizes().x()), cvRound(box.sizes().y()));
          faces.push_back(face);
        }
        cv::Mat mask;
        if (!faces.empty()) {
          v.has_landmarks = true;
          for (int l = 0; l < kNumLandmarks; ++l) v.landmarks[l] = Undistort(faces[0].points[l]);
          // Features on and around the face: the background may move between shots.
          std::vector<cv::Point> pts;
          for (const auto& p : faces[0].points) pts.emplace_back(cvRound(p.x()), cvRound(p.y()));
          std::vector<cv::Point> hull;
          cv::convexHull(pts, hull);
          mask = cv::Mat(bgr.size(), CV_8U, cv::Scalar(0));
          cv::fillConvexPoly(mask, hull, cv::Scalar(255));
          const int grow = std::max(3, faces[0].box.width / 4) | 1;
          cv::dilate(mask, mask, cv::getStructuringElement(cv::MORPH_ELLIPSE, {grow, grow}));
        }
        cv::Mat gray;
        cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
        // Noisy photos: a slight blur keeps SIFT on the skin's texture, not on the noise.
        if (EstimateImageNoise(bgr) > 0.8 / 255) cv::GaussianBlur(gray, gray, {0, 0}, 1.0);
        const cv::Ptr<cv::SIFT> sift =
            cv::SIFT::create(o_.max_features, 3, o_.sift_contrast, 10, 1.6);
        std::vector<cv::KeyPoint> keypoints;
        sift->detectAndCompute(gray, mask, keypoints, v.descriptors);
        for (const cv::KeyPoint& kp : keypoints) {
          const Eigen::Vector2d xy(kp.pt.x + 0.5, kp.pt.y + 0.5);
          v.raw.push_back(xy);
          v.features.push_back(Undistort(xy));
          v.colors.push_back(bgr.at<cv::Vec3b>(cvRound(kp.pt.y), cvRound(kp.pt.x)));
        }
        progress.Tick();
      }
    });
    progress.Finish();
    for (const std::string& e : errors) {
      if (!e.empty()) ThrowError(e);
    }
  }

  int NumWithLandmarks() const {
    return static_cast<int>(
        std::count_if(views_.begin(), views_.end(), [](const View& v) { return v.has_landmarks; }));
  }

  // Each view with landmarks: PnP against the mean model's landmarks. Views turned further
  // than landmark_init_max_yaw_deg are deferred (kept unregistered with that pose), except
  // that the two least turned views always register.
  void InitializeFromLandmarks() {
    std::vector<std::pair<double, int>> by_yaw;
    for (size_t i = 0; i < views_.size(); ++i) {
      View& v = views_[i];
      if (!v.has_landmarks) continue;
      std::vector<cv::Point3d> object;
      std::vector<cv::Point2d> image;
      for (int l = 0; l < kNumLandmarks; ++l) {
        object.emplace_back(model_.mean[l].x(), model_.mean[l].y(), model_.mean[l].z());
        image.emplace_back(v.landmarks[l].x(), v.landmarks[l].y());
      }
      if (SolvePose(object, image, 300, 3 * o_.landmark_sigma_px * Scale(), o_.min_pnp_landmarks,
                    &v) == 0) {
        LogInfo("face sfm: ", v.name, ": the landmarks give no consistent pose");
        continue;
      }
      if (v.ToCamera(model_.mean[30]).z() <= 0) continue;
      // The model looks along +Z: the yaw is the angle between that and the view's ray.
      const Eigen::Vector3d ray = (v.Center() - model_.mean[30]).normalized();
      by_yaw.emplace_back(std::acos(std::clamp(ray.z(), -1.0, 1.0)) * 180 / M_PI,
                          static_cast<int>(i));
    }
    std::sort(by_yaw.begin(), by_yaw.end());
    for (size_t k = 0; k < by_yaw.size(); ++k) {
      View& v = views_[by_yaw[k].second];
      LogDebug("face sfm: ", v.name, ": its landmarks put it ", by_yaw[k].first,
               " degrees from the face's front");
      if (by_yaw[k].first <= o_.landmark_init_max_yaw_deg || k < 2) {
        v.registered = true;
        v.source = "landmarks";
      } else {
        v.landmark_pose_deferred = true;
        std::copy(v.pose, v.pose + 6, v.landmark_pose);
      }
    }
  }

  // The views placed by their landmarks, checked against each other's features: a pair's
  // relative rotation from its verified matches (essential matrix) must agree with the one
  // their landmark poses give within landmark_check_max_deg. The views agreeing with the
  // agreeing pair of most matches are kept; the others are deferred (features first, their
  // landmarks only if features cannot place them). Returns how many were deferred; none
  // without an agreeing pair.
  int DeferDisagreeingLandmarkViews() {
    std::vector<int> placed;
    for (size_t i = 0; i < views_.size(); ++i) {
      if (views_[i].registered && views_[i].source == "landmarks")
        placed.push_back(static_cast<int>(i));
    }
    if (placed.size() < 2) return 0;
    std::map<std::pair<int, int>, std::vector<std::pair<int, int>>> shared;  // (a, b) -> features
    for (const Track& t : tracks_) {
      for (const auto& [a, fa] : t.observations) {
        for (const auto& [b, fb] : t.observations) {
          if (a < b && views_[a].registered && views_[b].registered)
            shared[{a, b}].emplace_back(fa, fb);
        }
      }
    }
    std::map<std::pair<int, int>, int> agreeing;  // pair -> matches, for the pairs that agree
    for (const auto& [pair, matches] : shared) {
      if (static_cast<int>(matches.size()) < o_.min_pair_inliers) continue;
      const View &a = views_[pair.first], &b = views_[pair.second];
      std::vector<cv::Point2d> pa, pb;
      for (const auto& [fa, fb] : matches) {
        pa.emplace_back(a.features[fa].x(), a.features[fa].y());
        pb.emplace_back(b.features[fb].x(), b.features[fb].y());
      }
      cv::Mat inlier;
      const cv::Mat e =
          cv::findEssentialMat(pa, pb, K(), cv::RANSAC, 0.999, o_.epipolar_px * Scale(), inlier);
      if (e.rows != 3 || e.cols != 3) continue;
      cv::Mat r, t;
      if (cv::recoverPose(e, pa, pb, K(), r, t, inlier) < o_.min_pair_inliers) continue;
      Eigen::Matrix3d r_features;
      cv::cv2eigen(r, r_features);
      const Eigen::Matrix3d r_landmarks =
          (b.CamFromWorld() * a.CamFromWorld().Inverse()).rotation.toRotationMatrix();
      const double deg =
          Eigen::AngleAxisd(r_features * r_landmarks.transpose()).angle() * 180 / M_PI;
      LogDebug("face sfm: ", a.name, " and ", b.name, ": their features turn them ",
               Eigen::AngleAxisd(r_features).angle() * 180 / M_PI, " degrees, their landmarks ",
               Eigen::AngleAxisd(r_landmarks).angle() * 180 / M_PI, " (", deg, " apart, ",
               matches.size(), " matches)");
      if (deg <= o_.landmark_check_max_deg) agreeing[pair] = static_cast<int>(matches.size());
    }
    if (agreeing.empty()) return 0;
    const auto seeds =
        std::max_element(agreeing.begin(), agreeing.end(), [](const auto& x, const auto& y) {
          return x.second < y.second;
        })->first;
    std::set<int> kept{seeds.first, seeds.second};
    for (bool grew = true; grew;) {
      grew = false;
      for (const auto& [pair, n] : agreeing) {
        const bool a = kept.count(pair.first), b = kept.count(pair.second);
        if (a != b) kept.insert(a ? pair.second : pair.first), grew = true;
      }
    }
    int deferred = 0;
    for (int i : placed) {
      if (kept.count(i)) continue;
      View& v = views_[i];
      v.registered = false;
      v.source.clear();
      v.landmark_pose_deferred = true;
      std::copy(v.pose, v.pose + 6, v.landmark_pose);
      LogInfo("face sfm: ", v.name,
              ": its landmark pose disagrees with the other views' "
              "features; trying its features first");
      ++deferred;
    }
    return deferred;
  }

  // Deferred views that their features could not place: registered from their landmarks.
  int RegisterDeferredByLandmarks() {
    int added = 0;
    for (View& v : views_) {
      if (v.registered || !v.landmark_pose_deferred) continue;
      std::copy(v.landmark_pose, v.landmark_pose + 6, v.pose);
      v.registered = true;
      v.source = "landmarks";
      ++added;
      LogInfo("face sfm: ", v.name, " registered by its landmarks (its features could not)");
    }
    return added;
  }

  // Verified SIFT matches between all pairs of views, merged into tracks.
  // guided: pairs of registered views are matched again with a looser ratio test and
  // verified by the epipolar geometry of their current poses (no RANSAC).
  void MatchAndBuildTracks(bool guided) {
    const int n = static_cast<int>(views_.size());
    std::vector<std::pair<int, int>> pairs;
    for (int i = 0; i < n; ++i) {
      for (int j = i + 1; j < n; ++j) pairs.emplace_back(i, j);
    }
    std::vector<std::vector<std::pair<int, int>>> matches(pairs.size());
    Progress progress("face sfm: matching", pairs.size());
    cv::parallel_for_(cv::Range(0, static_cast<int>(pairs.size())), [&](const cv::Range& range) {
      for (int p = range.start; p < range.end; ++p) {
        matches[p] = MatchPair(views_[pairs[p].first], views_[pairs[p].second], guided);
        progress.Tick();
      }
    });
    progress.Finish();
    // Union-find over (view, feature).
    std::vector<int> offset(n + 1, 0);
    for (int i = 0; i < n; ++i)
      offset[i + 1] = offset[i] + static_cast<int>(views_[i].features.size());
    sfm_internal::UnionFind tracks(offset[n]);
    int verified_pairs = 0;
    for (size_t p = 0; p < pairs.size(); ++p) {
      if (!matches[p].empty()) ++verified_pairs;
      for (const auto& [a, b] : matches[p]) {
        tracks.Join(offset[pairs[p].first] + a, offset[pairs[p].second] + b);
      }
    }
    std::map<int, Track> by_root;
    for (int i = 0; i < n; ++i) {
      for (int f = 0; f < static_cast<int>(views_[i].features.size()); ++f) {
        const int root = tracks.Find(offset[i] + f);
        by_root[root].observations.emplace_back(i, f);
      }
    }
    tracks_.clear();
    for (auto& [root, t] : by_root) {
      if (t.observations.size() < 2) continue;
      // A track seeing one view twice merged two different points: drop it.
      std::vector<int> seen;
      for (const auto& ob : t.observations) seen.push_back(ob.first);
      std::sort(seen.begin(), seen.end());
      if (std::adjacent_find(seen.begin(), seen.end()) != seen.end()) continue;
      tracks_.push_back(std::move(t));
    }
    LogInfo("face sfm: ", verified_pairs, " of ", pairs.size(), " image pairs verified, ",
            tracks_.size(), " tracks");
  }

  // Triangulates every track from its registered observations; keeps observations that agree.
  void TriangulateTracks() {
    for (Track& t : tracks_) {
      std::vector<std::pair<int, int>> obs;
      for (const auto& ob : t.observations) {
        if (views_[ob.first].registered) obs.push_back(ob);
      }
      t.triangulated = false;
      if (obs.size() < 2) continue;
      // The pair with the widest angle between rays.
      double best_angle = 0;
      Eigen::Vector3d best_point;
      bool found = false;
      for (size_t a = 0; a < obs.size(); ++a) {
        for (size_t b = a + 1; b < obs.size(); ++b) {
          Eigen::Vector3d p;
          if (!TriangulatePair(obs[a], obs[b], &p)) continue;
          const Eigen::Vector3d ra = (views_[obs[a].first].Center() - p).normalized();
          const Eigen::Vector3d rb = (views_[obs[b].first].Center() - p).normalized();
          const double angle = std::acos(std::clamp(ra.dot(rb), -1.0, 1.0));
          if (Agreeing(obs, p) >= 2 && angle > best_angle)
            best_angle = angle, best_point = p, found = true;
        }
      }
      // Points seen under less than 2 degrees are poorly placed in depth.
      if (!found || best_angle < 2 * M_PI / 180) continue;
      t.point = best_point;
      t.triangulated = true;
    }
  }

  // Views without a pose: PnP from their features' tracks with triangulated points. Only the
  // views seeing at least register_share of the best-seen one's points register in a round;
  // the others wait for the points the new views triangulate (if none of those registers, all
  // are tried).
  int RegisterByFeatures() {
    const auto corr = UnregisteredCorrespondences();
    size_t best = 0;
    for (size_t i = 0; i < views_.size(); ++i) {
      if (!views_[i].registered) best = std::max(best, corr[i].size());
    }
    const int share = static_cast<int>(std::ceil(o_.register_share * best));
    int added = RegisterFromCorrespondences(corr, std::max(o_.min_pnp_inliers, share));
    if (added == 0 && share > o_.min_pnp_inliers) {
      added = RegisterFromCorrespondences(corr, o_.min_pnp_inliers);
    }
    return added;
  }

  // Each view without a pose: its features on triangulated tracks, with their points.
  std::vector<std::vector<std::pair<int, Eigen::Vector3d>>> UnregisteredCorrespondences() const {
    std::vector<std::vector<std::pair<int, Eigen::Vector3d>>> corr(views_.size());
    for (const Track& t : tracks_) {
      if (!t.triangulated) continue;
      for (const auto& [v, f] : t.observations) {
        if (!views_[v].registered) corr[v].emplace_back(f, t.point);
      }
    }
    return corr;
  }

  int RegisterFromCorrespondences(
      const std::vector<std::vector<std::pair<int, Eigen::Vector3d>>>& corr, int min_points) {
    int added = 0;
    for (size_t i = 0; i < views_.size(); ++i) {
      View& v = views_[i];
      if (v.registered || static_cast<int>(corr[i].size()) < min_points) continue;
      std::vector<cv::Point3d> object;
      std::vector<cv::Point2d> image;
      for (const auto& [f, p] : corr[i]) {
        object.emplace_back(p.x(), p.y(), p.z());
        image.emplace_back(v.features[f].x(), v.features[f].y());
      }
      const int inliers =
          SolvePose(object, image, 500, FeatureThresholdPx(), o_.min_pnp_inliers, &v);
      if (inliers == 0) continue;
      v.registered = true;
      v.source = "features";
      ++added;
      LogInfo("face sfm: ", v.name, " registered by ", inliers, " of ", corr[i].size(),
              " feature points");
    }
    return added;
  }

  // Joint adjustment of poses, 3D landmarks, model coefficients and (optionally) feature
  // points and the focal length.
  // per_view_expression: each shot also has its own small change of expression, which its
  // landmarks (a blink, the mouth) and the face's feature points see. Returns the final cost.
  double Adjust(bool with_features, bool refine_focal, bool per_view_expression = false) {
    // Once feature tracks exist they fix the poses; the landmarks, whose definition differs
    // from the model's by a few pixels, then only hold the scale and the frame.
    const double landmark_weight = with_features ? o_.landmark_weight_with_features : 1.0;
    ceres::Problem problem;
    const Eigen::Vector3d center = FaceCenter();
    Eigen::Vector3d forward = FaceForward();
    const double contour_cos = std::cos(o_.contour_max_yaw_deg * M_PI / 180);
    for (View& v : views_) {
      if (!v.registered || !v.has_landmarks) continue;
      const bool frontal = (v.Center() - center).normalized().dot(forward) >= contour_cos;
      const double sigma = o_.landmark_sigma_px * Scale() / landmark_weight;
      for (int l = 0; l < kNumLandmarks; ++l) {
        if (l < 17 && !frontal) continue;
        if (per_view_expression) {
          problem.AddResidualBlock(
              DeformedReprojectionCost::Create(k_, v.landmarks[l], sigma, model_.expression[l]),
              new ceres::CauchyLoss(2.0), v.pose, landmarks3d_[l].data(), &focal_scale_,
              v.expression.data());
        } else {
          problem.AddResidualBlock(ReprojectionCost::Create(k_, v.landmarks[l], sigma),
                                   new ceres::CauchyLoss(2.0), v.pose, landmarks3d_[l].data(),
                                   &focal_scale_);
        }
      }
    }
    for (int l = 0; l < kNumLandmarks; ++l) {
      if (!problem.HasParameterBlock(landmarks3d_[l].data())) continue;
      problem.AddResidualBlock(
          LandmarkPriorCost::Create(model_.mean[l], model_.identity[l], model_.expression[l],
                                    o_.landmark_offset_sigma_m),
          nullptr, landmarks3d_[l].data(), alpha_.data(), beta_.data());
    }
    if (problem.HasParameterBlock(alpha_.data())) {
      problem.AddResidualBlock(CoefficientPrior<kIdentity>::Create(), nullptr, alpha_.data());
      problem.AddResidualBlock(CoefficientPrior<kExpression>::Create(), nullptr, beta_.data());
    }
    if (with_features) {
      const std::vector<int> vertex =
          per_view_expression ? FaceVertexOfTracks() : std::vector<int>(tracks_.size(), -1);
      for (size_t ti = 0; ti < tracks_.size(); ++ti) {
        Track& t = tracks_[ti];
        if (!t.triangulated) continue;
        for (const auto& [vi, f] : t.observations) {
          View& v = views_[vi];
          if (!v.registered || Residual({vi, f}, t.point) > FeatureThresholdPx()) continue;
          if (vertex[ti] < 0) {
            problem.AddResidualBlock(ReprojectionCost::Create(k_, v.features[f], 1.0),
                                     new ceres::CauchyLoss(1.0), v.pose, t.point.data(),
                                     &focal_scale_);
          } else {
            problem.AddResidualBlock(
                DeformedReprojectionCost::Create(
                    k_, v.features[f], 1.0,
                    model_.surface_expression.middleRows<3>(3 * vertex[ti]).cast<double>()),
                new ceres::CauchyLoss(1.0), v.pose, t.point.data(), &focal_scale_,
                v.expression.data());
          }
        }
      }
    }
    // The points and the shared coefficients take the first such shot's expression: a change
    // common to all shots would move them alike (a gauge, singular but for the priors).
    bool reference = true;
    for (View& v : views_) {
      if (!problem.HasParameterBlock(v.expression.data())) continue;
      if (reference) {
        v.expression.fill(0);
        problem.SetParameterBlockConstant(v.expression.data());
        reference = false;
        continue;
      }
      problem.AddResidualBlock(CoefficientPrior<kExpression>::Create(o_.expression_change), nullptr,
                               v.expression.data());
    }
    if (!problem.HasParameterBlock(&focal_scale_)) return 0;
    if (!refine_focal) problem.SetParameterBlockConstant(&focal_scale_);
    ceres::Solver::Options solver;
    // With the shots' expressions the reduced camera system is nearly dense (27 columns a
    // shot); CHOLMOD called it not positive definite in some steps of 10-24 views (numerically:
    // the same solution after Levenberg-Marquardt's retries), and dense is faster there.
    solver.linear_solver_type =
        per_view_expression && NumRegistered() <= 60 ? ceres::DENSE_SCHUR : ceres::SPARSE_SCHUR;
    solver.max_num_iterations = 100;
    solver.num_threads = o_.threads > 0 ? o_.threads : 2;
    ceres::Solver::Summary summary;
    ceres::Solve(solver, &problem, &summary);
    LogDebug("face sfm: adjustment ", summary.BriefReport());
    return summary.final_cost;
  }

  // Drops feature observations that disagree after an adjustment.
  void FilterTracks() {
    for (Track& t : tracks_) {
      if (t.triangulated && Agreeing(t.observations, t.point) < 2) t.triangulated = false;
    }
  }

  SparseModel ToModel(const Camera& out_camera, FaceSfmSummary* s) const {
    SparseModel model;
    Camera cam = out_camera;
    cam.camera_id = 1;
    model.cameras[1] = cam;
    // Photos of another size: the pinhole scaled to it (LoadViews resized only those).
    std::map<std::pair<int, int>, int> camera_of_size = {{{cam.width, cam.height}, 1}};
    const auto camera_id = [&](const View& v) {
      const auto [it, added] = camera_of_size.emplace(std::make_pair(v.photo_width, v.photo_height),
                                                      static_cast<int>(model.cameras.size()) + 1);
      if (added) {
        Intrinsics k = cam.GetIntrinsics();
        k.fx *= v.to_photo, k.fy *= v.to_photo, k.cx *= v.to_photo, k.cy *= v.to_photo;
        Camera scaled = Camera::Create(cam.model, v.photo_width, v.photo_height, k);
        scaled.camera_id = it->second;
        model.cameras[scaled.camera_id] = scaled;
      }
      return it->second;
    };
    int next = 1;
    std::vector<int> image_id(views_.size(), -1);
    const auto corr = UnregisteredCorrespondences();
    for (size_t i = 0; i < views_.size(); ++i) {
      const View& v = views_[i];
      if (!v.registered) {
        s->unregistered.push_back(v.name);
        s->why_unregistered[v.name] = WhyUnregistered(v, corr[i].size());
        continue;
      }
      (v.source == "landmarks" ? s->from_landmarks : s->from_features).push_back(v.name);
      // Deferred views get "landmarks" only from RegisterDeferredByLandmarks.
      if (v.source == "landmarks" && v.landmark_pose_deferred) s->landmarks_only.push_back(v.name);
      Image image;
      image.image_id = image_id[i] = next++;
      image.camera_id = camera_id(v);
      image.name = v.name;
      image.cam_from_world = v.CamFromWorld();
      model.images[image.image_id] = image;
    }
    int64_t next_point = 1;
    double sum = 0;
    int count = 0;
    for (const Track& t : tracks_) {
      if (!t.triangulated) continue;
      Point3D p;
      p.point3D_id = next_point;
      p.xyz = t.point;
      double error = 0;
      cv::Vec3d color(0, 0, 0);
      for (const auto& [vi, f] : t.observations) {
        if (!views_[vi].registered) continue;
        const double e = Residual({vi, f}, t.point);
        if (e > FeatureThresholdPx()) continue;
        Image& image = model.images.at(image_id[vi]);
        p.track.push_back({image.image_id, static_cast<int>(image.points2D.size())});
        image.points2D.push_back({views_[vi].raw[f] * views_[vi].to_photo, p.point3D_id});
        error += e, sum += e * e, ++count;
        color += cv::Vec3d(views_[vi].colors[f]);
      }
      if (p.track.size() < 2) {
        for (const TrackElement& te : p.track)
          model.images.at(te.image_id).points2D[te.point2D_idx].point3D_id = -1;
        continue;
      }
      color /= static_cast<double>(p.track.size());
      p.color = {static_cast<uint8_t>(color[2]), static_cast<uint8_t>(color[1]),
                 static_cast<uint8_t>(color[0])};
      p.error = error / p.track.size();
      model.points3D[p.point3D_id] = p;
      ++next_point;
    }
    s->points = static_cast<int>(model.points3D.size());
    s->expression_gain = expression_gain_, s->expression_kept = expression_kept_;
    s->feature_rms_px = count ? std::sqrt(sum / count) : 0;
    s->landmark_rms_px = LandmarkRms();
    return model;
  }

  // Everything after the landmark poses and the first matching: registration round by
  // round, then the final adjustments.
  void Reconstruct(bool refine_focal) {
    Adjust(/*with_features=*/false, /*refine_focal=*/false);
    for (int round = 0; round < 100; ++round) {
      TriangulateTracks();
      Adjust(/*with_features=*/true, refine_focal);
      TriangulateTracks();
      FilterTracks();
      if (RegisterByFeatures() == 0 && RegisterDeferredByLandmarks() == 0) break;
    }
    // Once every view has a pose, matches found again under the epipolar geometry make longer
    // tracks than the first, RANSAC-verified ones.
    Adjust(/*with_features=*/true, refine_focal);
    if (o_.guided_matching) {
      MatchAndBuildTracks(/*guided=*/true);
      TriangulateTracks();
      Adjust(/*with_features=*/true, refine_focal);
    }
    TriangulateTracks();
    FilterTracks();
    const double rigid_cost = Adjust(/*with_features=*/true, refine_focal);
    if (o_.expression_change <= 0) return;
    // The shots' changes of expression, kept only where they explain the residuals: on the
    // scan (a real head, whose shape the model's modes do not span) they lowered the
    // cost by 8 % and moved the cameras along flat directions, 0.17 -> 0.25 degrees; on two
    // 3DMM identities that blink and breathe, by 29-35 %: 0.24 -> 0.11 and 0.21 -> 0.10.
    const Snapshot rigid = Save();
    const double cost = Adjust(/*with_features=*/true, refine_focal, /*per_view_expression=*/true);
    const double gain = rigid_cost > 0 ? 1 - cost / rigid_cost : 0;
    const bool kept = gain >= o_.min_expression_gain;
    LogInfo("face sfm: the shots' changes of expression explain ", std::lround(100 * gain),
            " % of the residuals; ",
            kept ? "kept" : StrCat("not kept (below ", 100 * o_.min_expression_gain, " %)"));
    if (!kept) Restore(rigid);
    expression_gain_ = gain, expression_kept_ = kept;
  }

  // What view v lacked to be placed: a face pose, and enough features on points the placed
  // views triangulated (`matched` of them; min_pnp_inliers, as RegisterByFeatures asks).
  std::string WhyUnregistered(const View& v, size_t matched) const {
    // (A view deferred from its landmarks always registers by them in the end.)
    const std::string face =
        v.has_landmarks ? "its landmarks give no consistent pose" : "no face was found in it";
    if (matched < static_cast<size_t>(o_.min_pnp_inliers)) {
      return StrCat(face, ", and ", matched == 0 ? std::string("none") : StrCat("only ", matched),
                    " of its feature points match the placed photos' points, of ",
                    o_.min_pnp_inliers, " needed");
    }
    return StrCat(face, ", and its ", matched,
                  " feature points matched to the placed photos' points give no consistent pose");
  }

  int NumRegistered() const {
    return static_cast<int>(
        std::count_if(views_.begin(), views_.end(), [](const View& v) { return v.registered; }));
  }
  int NumTriangulated() const {
    return static_cast<int>(std::count_if(tracks_.begin(), tracks_.end(),
                                          [](const Track& t) { return t.triangulated; }));
  }

  double FocalScale() const { return focal_scale_; }

 private:
  // The adjusted parameters, to go back to.
  struct Snapshot {
    std::vector<std::array<double, 6>> poses;
    std::vector<std::array<double, kExpression>> expressions;
    std::vector<Eigen::Vector3d> points;
    std::array<Eigen::Vector3d, kNumLandmarks> landmarks3d;
    std::array<double, kIdentity> alpha;
    std::array<double, kExpression> beta;
    double focal_scale;
  };
  Snapshot Save() const {
    Snapshot s{{}, {}, {}, landmarks3d_, alpha_, beta_, focal_scale_};
    for (const View& v : views_) {
      s.poses.push_back({v.pose[0], v.pose[1], v.pose[2], v.pose[3], v.pose[4], v.pose[5]});
      s.expressions.push_back(v.expression);
    }
    for (const Track& t : tracks_) s.points.push_back(t.point);
    return s;
  }
  void Restore(const Snapshot& s) {
    for (size_t i = 0; i < views_.size(); ++i) {
      std::copy(s.poses[i].begin(), s.poses[i].end(), views_[i].pose);
      views_[i].expression = s.expressions[i];
    }
    for (size_t i = 0; i < tracks_.size(); ++i) tracks_[i].point = s.points[i];
    landmarks3d_ = s.landmarks3d, alpha_ = s.alpha, beta_ = s.beta, focal_scale_ = s.focal_scale;
  }

  double Scale() const { return std::max(camera_.width, camera_.height) / 800.0; }

  // PnP with RANSAC (EPnP), refined on the inliers; sets the view's pose and returns the
  // number of inliers, or 0 (pose untouched) below `min_inliers`.
  int SolvePose(const std::vector<cv::Point3d>& object, const std::vector<cv::Point2d>& image,
                int iterations, double threshold_px, int min_inliers, View* v) const {
    cv::Mat rvec, tvec;
    std::vector<int> inliers;
    if (!cv::solvePnPRansac(object, image, K(), cv::noArray(), rvec, tvec, false, iterations,
                            threshold_px, 0.999, inliers, cv::SOLVEPNP_EPNP) ||
        static_cast<int>(inliers.size()) < min_inliers) {
      return 0;
    }
    std::vector<cv::Point3d> in_object;
    std::vector<cv::Point2d> in_image;
    for (int i : inliers) in_object.push_back(object[i]), in_image.push_back(image[i]);
    cv::solvePnP(in_object, in_image, K(), cv::noArray(), rvec, tvec, true, cv::SOLVEPNP_ITERATIVE);
    for (int i = 0; i < 3; ++i)
      v->pose[i] = rvec.at<double>(i), v->pose[3 + i] = tvec.at<double>(i);
    return static_cast<int>(inliers.size());
  }

  Eigen::Matrix3d Calibration() const {
    Eigen::Matrix3d k;
    k << focal_scale_ * k_.fx, 0, k_.cx, 0, focal_scale_ * k_.fy, k_.cy, 0, 0, 1;
    return k;
  }
  cv::Mat K() const {
    cv::Mat k;
    cv::eigen2cv(Calibration(), k);
    return k;
  }

  double FeatureThresholdPx() const { return o_.max_reprojection_px * Scale(); }

  // Per track: the fitted face's vertex its point lies on (within kFaceSurfaceRadiusM, for
  // the current coefficients), or -1: off the face (hair, the room) or not triangulated.
  std::vector<int> FaceVertexOfTracks() const {
    std::vector<int> out(tracks_.size(), -1);
    if (model_.surface_mean.size() == 0) return out;
    const Eigen::Map<const Eigen::Matrix<double, kIdentity, 1>> alpha(alpha_.data());
    const Eigen::Map<const Eigen::Matrix<double, kExpression, 1>> beta(beta_.data());
    const Eigen::VectorXf surface = model_.surface_mean +
                                    model_.surface_identity * alpha.cast<float>() +
                                    model_.surface_expression * beta.cast<float>();
    std::vector<Eigen::Vector3d> vertices(surface.size() / 3);
    for (size_t v = 0; v < vertices.size(); ++v) {
      vertices[v] = surface.segment<3>(3 * v).cast<double>();
    }
    const PointGrid grid(vertices, kFaceSurfaceRadiusM);
    for (size_t i = 0; i < tracks_.size(); ++i) {
      if (!tracks_[i].triangulated) continue;
      double distance = 0;
      const int v = grid.Nearest(tracks_[i].point, 1, &distance);
      if (v >= 0 && distance < kFaceSurfaceRadiusM) out[i] = v;
    }
    return out;
  }

  // Registered observations of a track within the feature threshold of `point`.
  int Agreeing(const std::vector<std::pair<int, int>>& observations,
               const Eigen::Vector3d& point) const {
    int agree = 0;
    for (const auto& ob : observations) {
      agree += views_[ob.first].registered && Residual(ob, point) <= FeatureThresholdPx();
    }
    return agree;
  }

  Eigen::Vector2d Undistort(const Eigen::Vector2d& pixel) const {
    if (!camera_.HasDistortion()) return pixel;
    const Eigen::Vector2d n = camera_.CamFromImg(pixel);
    return {k_.fx * n.x() + k_.cx, k_.fy * n.y() + k_.cy};
  }

  Eigen::Vector3d FaceCenter() const {
    return 0.25 * (landmarks3d_[36] + landmarks3d_[45] + landmarks3d_[48] + landmarks3d_[54]);
  }
  Eigen::Vector3d FaceForward() const {
    const Eigen::Vector3d eyes = 0.5 * (landmarks3d_[36] + landmarks3d_[45]);
    const Eigen::Vector3d mouth = 0.5 * (landmarks3d_[48] + landmarks3d_[54]);
    Eigen::Vector3d f = (landmarks3d_[45] - landmarks3d_[36]).cross(mouth - eyes).normalized();
    if ((landmarks3d_[30] - FaceCenter()).dot(f) < 0) f = -f;
    return f;
  }

  double Residual(const std::pair<int, int>& ob, const Eigen::Vector3d& p) const {
    const View& v = views_[ob.first];
    const Eigen::Vector3d pc = v.ToCamera(p);
    if (pc.z() <= 0) return 1e9;
    return (k_.Project(pc, focal_scale_) - v.features[ob.second]).norm();
  }

  bool TriangulatePair(const std::pair<int, int>& a, const std::pair<int, int>& b,
                       Eigen::Vector3d* point) const {
    return TriangulatePoint(views_[a.first].CamFromWorld(), Normalized(a),
                            views_[b.first].CamFromWorld(), Normalized(b), point);
  }

  Eigen::Vector2d Normalized(const std::pair<int, int>& ob) const {
    const Eigen::Vector2d& uv = views_[ob.first].features[ob.second];
    return {(uv.x() - k_.cx) / (focal_scale_ * k_.fx), (uv.y() - k_.cy) / (focal_scale_ * k_.fy)};
  }

  std::vector<std::pair<int, int>> MatchPair(const View& a, const View& b, bool guided) const {
    guided = guided && a.registered && b.registered;
    const double ratio = guided ? o_.guided_ratio : o_.ratio;
    std::vector<std::pair<int, int>> out;
    if (a.descriptors.rows < 8 || b.descriptors.rows < 8) return out;
    const std::vector<std::pair<int, int>> candidates =
        sfm_internal::MutualRatioMatches(a.descriptors, b.descriptors, ratio);
    std::vector<cv::Point2f> pa, pb;
    for (const auto& [i, j] : candidates) {
      pa.emplace_back(a.features[i].x(), a.features[i].y());
      pb.emplace_back(b.features[j].x(), b.features[j].y());
    }
    if (static_cast<int>(candidates.size()) < o_.min_pair_inliers) return out;
    if (guided) {
      const Eigen::Matrix3d F = Fundamental(a, b);
      for (const auto& [i, j] : candidates) {
        if (Sampson(F, a.features[i], b.features[j]) < o_.epipolar_px * Scale())
          out.emplace_back(i, j);
      }
      if (static_cast<int>(out.size()) < o_.min_pair_inliers) out.clear();
      return out;
    }
    std::vector<uint8_t> inlier;
    const cv::Mat F =
        cv::findFundamentalMat(pa, pb, cv::FM_RANSAC, o_.epipolar_px * Scale(), 0.999, inlier);
    if (F.empty()) return out;
    for (size_t i = 0; i < candidates.size(); ++i) {
      if (inlier[i]) out.push_back(candidates[i]);
    }
    if (static_cast<int>(out.size()) < o_.min_pair_inliers) out.clear();
    return out;
  }

  // x_b^T F x_a = 0 for the current poses and intrinsics.
  Eigen::Matrix3d Fundamental(const View& a, const View& b) const {
    const Rigid3d b_from_a = b.CamFromWorld() * a.CamFromWorld().Inverse();
    const Eigen::Matrix3d r = b_from_a.rotation.toRotationMatrix();
    const Eigen::Vector3d& t = b_from_a.translation;
    Eigen::Matrix3d tx;
    tx << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
    const Eigen::Matrix3d k_inv = Calibration().inverse();
    return k_inv.transpose() * tx * r * k_inv;
  }

  // First-order geometric distance of a correspondence to the epipolar constraint, px.
  static double Sampson(const Eigen::Matrix3d& F, const Eigen::Vector2d& xa,
                        const Eigen::Vector2d& xb) {
    const Eigen::Vector3d a = xa.homogeneous(), b = xb.homogeneous();
    const Eigen::Vector3d fa = F * a, fb = F.transpose() * b;
    const double e = b.dot(fa);
    return std::abs(e) /
           std::sqrt(fa.x() * fa.x() + fa.y() * fa.y() + fb.x() * fb.x() + fb.y() * fb.y());
  }

  double LandmarkRms() const {
    double sum = 0;
    int n = 0;
    for (const View& v : views_) {
      if (!v.registered || !v.has_landmarks) continue;
      for (int l = 17; l < kNumLandmarks; ++l) {
        const Eigen::Vector3d pc = v.ToCamera(landmarks3d_[l]);
        if (pc.z() <= 0) continue;
        sum += (k_.Project(pc, focal_scale_) - v.landmarks[l]).squaredNorm(), ++n;
      }
    }
    return n ? std::sqrt(sum / n) : 0;
  }

  const FaceSfmOptions& o_;
  Camera camera_;
  Pinhole k_;
  FaceLandmarkModel model_;
  double expression_gain_ = 0;
  bool expression_kept_ = false;
  std::vector<View> views_;
  std::vector<Track> tracks_;
  std::array<Eigen::Vector3d, kNumLandmarks> landmarks3d_;
  std::array<double, kIdentity> alpha_;
  std::array<double, kExpression> beta_;
  double focal_scale_ = 1;
};

}  // namespace

SparseModel RecoverCamerasFromFace(const std::string& images_dir,
                                   const std::vector<std::string>& names, const Camera* calibration,
                                   const FaceSfmOptions& o, FaceSfmSummary* summary,
                                   const std::map<std::string, Landmarks2D>* landmarks) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  if (names.size() < 2) ThrowError("sfm: face-aware recovery needs at least 2 photos.");
  Camera camera;
  if (calibration) {
    camera = *calibration;
  } else {
    const cv::Mat first = ReadImage(JoinPath(images_dir, names[0]));
    Intrinsics k;
    k.fx = k.fy = o.focal_guess * std::max(first.cols, first.rows);
    k.cx = 0.5 * first.cols, k.cy = 0.5 * first.rows;
    camera = Camera::Create(CameraModel::kSimplePinhole, first.cols, first.rows, k);
  }
  FaceSfm sfm(o, camera);
  sfm.LoadViews(images_dir, names, landmarks, /*resizable=*/calibration == nullptr);
  if (sfm.NumWithLandmarks() < 2) {
    ThrowError("sfm: a face was found in ", sfm.NumWithLandmarks(), " of ", names.size(),
               " photos in '", images_dir,
               "'; face-aware camera recovery needs at least 2 views of the face (frontal to "
               "about 40 degrees).");
  }
  sfm.InitializeFromLandmarks();
  sfm.MatchAndBuildTracks(/*guided=*/false);
  const bool refine_focal = calibration == nullptr && o.refine_focal;
  // Two hypotheses when a landmark pose disagrees with the features: as detected (the
  // adjustment often turns a pose 30 degrees off into place), and with those views placed by
  // their features first (a detector that put a view 50 degrees round at 10 made it a seed,
  // and the views registered from it came out as far off, self-consistently). The one that
  // registers more views, then triangulates more points, is kept.
  FaceSfm checked = sfm;
  const bool two = checked.DeferDisagreeingLandmarkViews() > 0;
  sfm.Reconstruct(refine_focal);
  const FaceSfm* best = &sfm;
  if (two) {
    checked.Reconstruct(refine_focal);
    const auto score = [](const FaceSfm& h) {
      return std::make_pair(h.NumRegistered(), h.NumTriangulated());
    };
    LogInfo("face sfm: with the landmark poses as detected ", sfm.NumRegistered(), " views and ",
            sfm.NumTriangulated(), " points; with the disagreeing ones placed by features ",
            checked.NumRegistered(), " views and ", checked.NumTriangulated(), " points");
    if (score(checked) > score(sfm)) best = &checked;
  }
  // The written camera: the calibration, or the refined pinhole.
  Camera out = camera;
  if (!calibration) {
    Intrinsics k = camera.GetIntrinsics();
    k.fx *= best->FocalScale(), k.fy *= best->FocalScale();
    out = Camera::Create(CameraModel::kSimplePinhole, camera.width, camera.height, k);
  }
  FaceSfmSummary s;
  const SparseModel model = best->ToModel(out, &s);
  s.focal_px = out.GetIntrinsics().fx;
  if (model.images.size() < 2) {
    ThrowError("sfm: face-aware recovery registered ", model.images.size(), " of ", names.size(),
               " photos in '", images_dir, "'; more views of the face are needed.");
  }
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (summary) *summary = s;
  return model;
}

}  // namespace facemvs
