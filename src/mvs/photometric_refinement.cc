#include "facemvs/mvs/photometric_refinement.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "facemvs/core/error.h"
#include "facemvs/core/logging.h"
#include "view_selection.h"

namespace facemvs {
namespace {

// Bilinear sample at (x, y) in continuous pixel coordinates (pixel i spans [i, i + 1)).
inline bool Sample(const cv::Mat& g, double x, double y, float* out) {
  const double u = x - 0.5, v = y - 0.5;
  const int x0 = static_cast<int>(std::floor(u)), y0 = static_cast<int>(std::floor(v));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= g.cols || y0 + 1 >= g.rows) return false;
  const float a = static_cast<float>(u - x0), b = static_cast<float>(v - y0);
  const float* r0 = g.ptr<float>(y0) + x0;
  const float* r1 = g.ptr<float>(y0 + 1) + x0;
  *out = (1 - b) * ((1 - a) * r0[0] + a * r0[1]) + b * ((1 - a) * r1[0] + a * r1[1]);
  return true;
}

struct ViewGeometry {
  Eigen::Matrix3d k, k_inv;
  Rigid3d cam_from_world;
  const cv::Mat* gray = nullptr;
  Eigen::Matrix3d coarse_k;
  const CoarseView* coarse = nullptr;
  Eigen::Vector3d Center() const { return cam_from_world.Inverse().translation; }
};

// A textured point of a reference view: its pixel there (full size), and its tangent plane.
struct Track {
  int ref = -1;
  Eigen::Vector2d pixel;
  Eigen::Vector3d point, normal;  // world
  double distance = 0;            // from the reference camera
};

struct Match {
  int track = -1, view = -1;
  Eigen::Vector2d pixel;
  double offset = 0;
};

// Reprojection of a world point through a corrected pose: delta (angle-axis, translation)
// applied in the camera frame after the initial cam_from_world, and the focal length scaled.
struct CorrectedReprojection {
  CorrectedReprojection(const Eigen::Matrix3d& k, const Rigid3d& pose, const Eigen::Vector2d& obs)
      : fx(k(0, 0)),
        fy(k(1, 1)),
        cx(k(0, 2)),
        cy(k(1, 2)),
        r(pose.rotation.toRotationMatrix()),
        t(pose.translation),
        obs(obs) {}
  template <typename T>
  bool operator()(const T* delta, const T* point, const T* focal, T* residual) const {
    T p[3];
    for (int i = 0; i < 3; ++i) {
      p[i] = T(r(i, 0)) * point[0] + T(r(i, 1)) * point[1] + T(r(i, 2)) * point[2] + T(t(i));
    }
    T q[3];
    ceres::AngleAxisRotatePoint(delta, p, q);
    for (int i = 0; i < 3; ++i) q[i] += delta[3 + i];
    residual[0] = focal[0] * T(fx) * q[0] / q[2] + T(cx) - T(obs.x());
    residual[1] = focal[0] * T(fy) * q[1] / q[2] + T(cy) - T(obs.y());
    return true;
  }
  static ceres::CostFunction* Create(const Eigen::Matrix3d& k, const Rigid3d& pose,
                                     const Eigen::Vector2d& obs) {
    return new ceres::AutoDiffCostFunction<CorrectedReprojection, 2, 6, 3, 1>(
        new CorrectedReprojection(k, pose, obs));
  }
  double fx, fy, cx, cy;
  Eigen::Matrix3d r;
  Eigen::Vector3d t;
  Eigen::Vector2d obs;
};

struct CorrectionPrior {
  CorrectionPrior(double sigma_rotation, double sigma_translation)
      : sr(sigma_rotation), st(sigma_translation) {}
  template <typename T>
  bool operator()(const T* delta, T* residual) const {
    for (int i = 0; i < 3; ++i) residual[i] = delta[i] / T(sr);
    for (int i = 3; i < 6; ++i) residual[i] = delta[i] / T(st);
    return true;
  }
  static ceres::CostFunction* Create(double sigma_rotation, double sigma_translation) {
    return new ceres::AutoDiffCostFunction<CorrectionPrior, 6, 6>(
        new CorrectionPrior(sigma_rotation, sigma_translation));
  }
  double sr, st;
};

Rigid3d Corrected(const Rigid3d& pose, const double* delta) {
  const Eigen::Vector3d w(delta[0], delta[1], delta[2]);
  Rigid3d d;
  if (w.norm() > 1e-15)
    d.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(w.norm(), w.normalized()));
  d.translation = Eigen::Vector3d(delta[3], delta[4], delta[5]);
  return d * pose;
}

// Textured pixels of view `id` with coarse depth, spread over a grid, as tracks.
std::vector<Track> PickTracks(int id, const ViewGeometry& v,
                              const PhotometricRefinementOptions& o) {
  const cv::Mat& depth = v.coarse->depth;
  const cv::Mat& normal = v.coarse->normal;
  const cv::Mat& gray = *v.gray;
  const double sx = static_cast<double>(gray.cols) / depth.cols;
  const double sy = static_cast<double>(gray.rows) / depth.rows;
  const int valid = cv::countNonZero(depth > 0);
  if (valid < 50) return {};
  const int cell = std::max(2, static_cast<int>(std::sqrt(valid / (2.0 * o.samples_per_view))));
  cv::Mat eig;
  cv::cornerMinEigenVal(gray, eig, 5, 3);
  const int margin = o.patch_radius + 2;
  struct Candidate {
    float score;
    int x, y;  // full size
    int cx, cy;
  };
  std::vector<Candidate> best;
  for (int y0 = 0; y0 < depth.rows; y0 += cell) {
    for (int x0 = 0; x0 < depth.cols; x0 += cell) {
      Candidate c{-1, 0, 0, 0, 0};
      for (int y = y0; y < std::min(depth.rows, y0 + cell); ++y) {
        for (int x = x0; x < std::min(depth.cols, x0 + cell); ++x) {
          if (depth.at<float>(y, x) <= 0 || normal.at<cv::Vec3f>(y, x)[2] >= 0) continue;
          const int fx = static_cast<int>((x + 0.5) * sx), fy = static_cast<int>((y + 0.5) * sy);
          if (fx < margin || fy < margin || fx >= gray.cols - margin || fy >= gray.rows - margin) {
            continue;
          }
          const float s = eig.at<float>(fy, fx);
          if (s > c.score) c = {s, fx, fy, x, y};
        }
      }
      if (c.score > 0) best.push_back(c);
    }
  }
  std::sort(best.begin(), best.end(),
            [](const Candidate& a, const Candidate& b) { return a.score > b.score; });
  if (static_cast<int>(best.size()) > o.samples_per_view) best.resize(o.samples_per_view);
  const Rigid3d world_from_cam = v.cam_from_world.Inverse();
  const Eigen::Matrix3d r_wc = world_from_cam.rotation.toRotationMatrix();
  std::vector<Track> tracks;
  for (const Candidate& c : best) {
    const float d = depth.at<float>(c.cy, c.cx);
    const cv::Vec3f nv = normal.at<cv::Vec3f>(c.cy, c.cx);
    const Eigen::Vector3d n = Eigen::Vector3d(nv[0], nv[1], nv[2]).normalized();
    const Eigen::Vector3d coarse_point =
        d * (v.coarse_k.inverse() * Eigen::Vector3d(c.cx + 0.5, c.cy + 0.5, 1));
    // The full-size pixel's ray on the coarse tangent plane.
    const Eigen::Vector3d pixel(c.x + 0.5, c.y + 0.5, 1);
    const Eigen::Vector3d ray = v.k_inv * pixel;
    const double denominator = n.dot(ray);
    if (!(denominator < -0.3 * ray.norm())) continue;  // seen too obliquely
    const Eigen::Vector3d point = ray * (n.dot(coarse_point) / denominator);
    Track t;
    t.ref = id;
    t.pixel = pixel.head<2>();
    t.point = world_from_cam * point;
    t.normal = r_wc * n;
    t.distance = point.norm();
    tracks.push_back(t);
  }
  return tracks;
}

// The best NCC offset of the track's reference patch in view `v`, warped through its plane.
bool MatchTrack(const Track& t, const ViewGeometry& ref, const ViewGeometry& v,
                const PhotometricRefinementOptions& o, int search_radius, Match* out) {
  const Eigen::Vector3d center_ref = ref.Center(), center_v = v.Center();
  const Eigen::Vector3d to_ref = (center_ref - t.point).normalized();
  const Eigen::Vector3d to_v = (center_v - t.point).normalized();
  if (to_ref.dot(to_v) < std::cos(o.max_view_angle_deg * M_PI / 180)) return false;
  if (t.normal.dot(to_v) < 0.3) return false;
  // Occlusion: where the view has coarse depth, it must agree.
  const Eigen::Vector3d pv = v.cam_from_world * t.point;
  if (pv.z() <= 0) return false;
  const Eigen::Vector3d qc = v.coarse_k * pv / pv.z();
  const int ix = static_cast<int>(qc.x()), iy = static_cast<int>(qc.y());
  const cv::Mat& cd = v.coarse->depth;
  if (ix < 0 || iy < 0 || ix >= cd.cols || iy >= cd.rows) return false;
  const float dv = cd.at<float>(iy, ix);
  if (dv > 0 && std::abs(dv - pv.z()) > 0.01 * pv.z()) return false;
  // The plane in the reference camera, and the patch's positions in the view.
  const Eigen::Matrix3d r_ref = ref.cam_from_world.rotation.toRotationMatrix();
  const Eigen::Vector3d n_ref = r_ref * t.normal;
  const Eigen::Vector3d x_ref = ref.cam_from_world * t.point;
  const Rigid3d v_from_ref = v.cam_from_world * ref.cam_from_world.Inverse();
  const int r = o.patch_radius, side = 2 * r + 1;
  std::vector<float> patch(side * side);
  std::vector<Eigen::Vector2d> where(side * side);
  const cv::Mat& ref_gray = *ref.gray;
  double mean = 0;
  for (int dy = -r, i = 0; dy <= r; ++dy) {
    for (int dx = -r; dx <= r; ++dx, ++i) {
      const int px = static_cast<int>(t.pixel.x()) + dx, py = static_cast<int>(t.pixel.y()) + dy;
      if (px < 0 || py < 0 || px >= ref_gray.cols || py >= ref_gray.rows) return false;
      patch[i] = ref_gray.at<float>(py, px);
      mean += patch[i];
      const Eigen::Vector3d ray = ref.k_inv * Eigen::Vector3d(px + 0.5, py + 0.5, 1);
      const double denominator = n_ref.dot(ray);
      if (std::abs(denominator) < 1e-9) return false;
      const Eigen::Vector3d on_plane = ray * (n_ref.dot(x_ref) / denominator);
      const Eigen::Vector3d q = v.k * (v_from_ref * on_plane);
      if (q.z() <= 0) return false;
      where[i] = q.head<2>() / q.z();
    }
  }
  const int n = side * side;
  mean /= n;
  double var = 0;
  for (float& p : patch) {
    p -= static_cast<float>(mean);
    var += p * p;
  }
  if (var < 1e-8 * n) return false;
  // The whole-pixel search on every other pixel of the patch (a quarter of the cost).
  std::vector<int> coarse;
  for (int dy = 0; dy < side; dy += 2) {
    for (int dx = 0; dx < side; dx += 2) coarse.push_back(dy * side + dx);
  }
  const int nc = static_cast<int>(coarse.size());
  std::vector<float> coarse_patch(nc);
  double coarse_mean = 0, coarse_var = 0;
  for (int k = 0; k < nc; ++k) coarse_mean += patch[coarse[k]];
  coarse_mean /= nc;
  for (int k = 0; k < nc; ++k) {
    coarse_patch[k] = static_cast<float>(patch[coarse[k]] - coarse_mean);
    coarse_var += coarse_patch[k] * coarse_patch[k];
  }
  if (coarse_var < 1e-8 * nc) return false;
  const int s = search_radius, grid = 2 * s + 1;
  std::vector<double> ncc(grid * grid, -2);
  std::vector<float> values(n);
  // The offsets are whole pixels, so each sample's bilinear taps and weights (as Sample finds
  // them) are the same at every offset, only shifted: found once, and the offsets that keep
  // every tap inside the image are those within the taps' bounding box.
  const cv::Mat& gray = *v.gray;
  const std::ptrdiff_t stride = static_cast<std::ptrdiff_t>(gray.step1());
  std::vector<std::ptrdiff_t> tap(nc);
  std::vector<std::array<float, 4>> weight(nc);
  int min_x = std::numeric_limits<int>::max(), min_y = min_x, max_x = -min_x, max_y = -min_x;
  for (int k = 0; k < nc; ++k) {
    const double u = where[coarse[k]].x() - 0.5, w = where[coarse[k]].y() - 0.5;
    const int x0 = static_cast<int>(std::floor(u)), y0 = static_cast<int>(std::floor(w));
    const float a = static_cast<float>(u - x0), b = static_cast<float>(w - y0);
    min_x = std::min(min_x, x0), max_x = std::max(max_x, x0);
    min_y = std::min(min_y, y0), max_y = std::max(max_y, y0);
    tap[k] = y0 * stride + x0;
    weight[k] = {1 - a, a, 1 - b, b};
  }
  const float* origin = gray.ptr<float>(0);
  for (int oy = -s; oy <= s; ++oy) {
    if (min_y + oy < 0 || max_y + oy + 1 >= gray.rows) continue;
    for (int ox = -s; ox <= s; ++ox) {
      if (min_x + ox < 0 || max_x + ox + 1 >= gray.cols) continue;
      const std::ptrdiff_t shift = oy * stride + ox;
      double sum = 0, sum2 = 0, cross = 0;
      for (int k = 0; k < nc; ++k) {
        const float* r0 = origin + (tap[k] + shift);
        const float* r1 = r0 + stride;
        const std::array<float, 4>& c = weight[k];
        // Sample's arithmetic, in its order: the same values.
        const float value =
            c[2] * (c[0] * r0[0] + c[1] * r0[1]) + c[3] * (c[0] * r1[0] + c[1] * r1[1]);
        sum += value;
        sum2 += static_cast<double>(value) * value;
        cross += static_cast<double>(value) * coarse_patch[k];
      }
      const double vv = sum2 - sum * sum / nc;
      if (vv < 1e-8 * nc) continue;
      ncc[(oy + s) * grid + ox + s] = cross / std::sqrt(vv * coarse_var);
    }
  }
  const int best = static_cast<int>(std::max_element(ncc.begin(), ncc.end()) - ncc.begin());
  const int bx = best % grid, by = best / grid;
  if (ncc[best] < o.min_ncc - 0.1 || bx == 0 || by == 0 || bx == grid - 1 || by == grid - 1) {
    return false;
  }
  // Sub-pixel: Gauss-Newton on the offset with a gain and bias (Lucas & Kanade 1981). A
  // parabola through the grid's NCC values would lock onto whole pixels of the offset, that is
  // onto the prediction, and the adjustment would only confirm the poses it started from.
  Eigen::Vector2d offset(bx - s, by - s);
  double gain = 1, bias = 0;
  {
    double mv = 0, m2 = 0;
    for (int i = 0; i < n; ++i) {
      Sample(*v.gray, where[i].x() + offset.x(), where[i].y() + offset.y(), &values[i]);
      mv += values[i];
      m2 += static_cast<double>(values[i]) * values[i];
    }
    mv /= n;
    const double sv = std::sqrt(std::max(1e-12, m2 / n - mv * mv));
    gain = std::sqrt(var / n) / sv;
    bias = -gain * mv;
  }
  bool converged = false;
  for (int it = 0; it < 10 && !converged; ++it) {
    Eigen::Matrix4d h = Eigen::Matrix4d::Zero();
    Eigen::Vector4d g = Eigen::Vector4d::Zero();
    for (int i = 0; i < n; ++i) {
      const double x = where[i].x() + offset.x(), y = where[i].y() + offset.y();
      float c, xm, xp, ym, yp;
      if (!Sample(*v.gray, x, y, &c) || !Sample(*v.gray, x - 0.5, y, &xm) ||
          !Sample(*v.gray, x + 0.5, y, &xp) || !Sample(*v.gray, x, y - 0.5, &ym) ||
          !Sample(*v.gray, x, y + 0.5, &yp)) {
        return false;
      }
      const Eigen::Vector4d j(gain * (xp - xm), gain * (yp - ym), c, 1);
      const double residual = gain * c + bias - patch[i];
      h += j * j.transpose();
      g += j * residual;
    }
    const Eigen::Vector4d step = h.ldlt().solve(-g);
    if (!step.allFinite()) return false;
    offset += step.head<2>();
    gain += step(2);
    bias += step(3);
    converged = step.head<2>().norm() < 0.002;
    if ((offset - Eigen::Vector2d(bx - s, by - s)).cwiseAbs().maxCoeff() > 1.0) return false;
  }
  if (!converged) return false;
  {  // The whole patch's NCC where it settled decides.
    double sum = 0, sum2 = 0, cross = 0;
    for (int i = 0; i < n; ++i) {
      float value;
      if (!Sample(*v.gray, where[i].x() + offset.x(), where[i].y() + offset.y(), &value)) {
        return false;
      }
      sum += value;
      sum2 += static_cast<double>(value) * value;
      cross += static_cast<double>(value) * patch[i];
    }
    const double vv = sum2 - sum * sum / n;
    if (vv < 1e-8 * n || cross / std::sqrt(vv * var) < o.min_ncc) return false;
  }
  const int center = r * side + r;
  out->pixel = where[center] + offset;
  out->offset = offset.norm();
  return true;
}

}  // namespace

void PhotometricRefinementOptions::Check() const {
  if (samples_per_view < 1 || views_per_point < 1 || patch_radius < 1 || search_radius < 1 ||
      rounds < 1 || !(min_ncc > -1 && min_ncc < 1) || !(max_view_angle_deg > 0) ||
      !(huber_px > 0) || !(rotation_prior_deg > 0) || !(translation_prior_fraction > 0) ||
      !(max_rotation_deg > 0) || !(max_translation_fraction > 0) ||
      !(max_focal_change > 0 && max_focal_change < 1) || !(agree_px >= 0)) {
    ThrowError("Photometric refinement options are out of range.");
  }
}

PhotometricRefinement RefinePosesPhotometric(const SparseModel& model,
                                             const std::map<int, cv::Mat>& gray,
                                             const SparseModel& coarse,
                                             const std::map<int, CoarseView>& views,
                                             const PhotometricRefinementOptions& o,
                                             PhotometricRefinementSummary* summary) {
  o.Check();
  PhotometricRefinementSummary s;
  std::map<int, ViewGeometry> geometry;
  for (const auto& [id, cv] : views) {
    if (!model.images.count(id) || !coarse.images.count(id) || !gray.count(id)) continue;
    FACEMVS_CHECK(gray.at(id).type() == CV_32F);
    ViewGeometry g;
    const Image& image = model.images.at(id);
    g.k = model.CameraOf(image).CalibrationMatrix();
    g.k_inv = g.k.inverse();
    g.cam_from_world = image.cam_from_world;
    g.gray = &gray.at(id);
    g.coarse_k = coarse.CameraOf(coarse.images.at(id)).CalibrationMatrix();
    g.coarse = &cv;
    geometry[id] = g;
  }
  s.views = static_cast<int>(geometry.size());
  PhotometricRefinement result;
  std::map<int, Rigid3d>& out = result.cam_from_world;
  if (geometry.size() < 2) {
    if (summary) *summary = s;
    return result;
  }
  // One focal-length scale per camera, refined where at least 3 views share it.
  std::map<int, double> focal;
  std::map<int, int> views_of_camera;
  for (const auto& [id, g] : geometry) ++views_of_camera[model.images.at(id).camera_id];
  for (const auto& [camera, n] : views_of_camera) focal[camera] = 1.0;
  const auto focal_of = [&](int id) { return &focal.at(model.images.at(id).camera_id); };
  const auto refines_focal = [&](int camera) {
    return o.refine_focal && views_of_camera.at(camera) >= 3;
  };
  // View `id`'s calibration with its camera's current focal-length scale.
  const auto scaled_k = [&](int id) {
    Eigen::Matrix3d k = geometry.at(id).k;
    k(0, 0) *= *focal_of(id);
    k(1, 1) *= *focal_of(id);
    return k;
  };
  std::vector<Track> tracks;
  for (const auto& [id, g] : geometry) {
    std::vector<Track> t = PickTracks(id, g, o);
    tracks.insert(tracks.end(), t.begin(), t.end());
  }
  std::vector<int> ids;
  for (const auto& [id, g] : geometry) ids.push_back(id);
  std::map<int, std::array<double, 6>> delta;
  for (int id : ids) delta[id] = {0, 0, 0, 0, 0, 0};
  std::vector<Eigen::Vector3d> initial_points;
  for (const Track& t : tracks) initial_points.push_back(t.point);
  std::vector<bool> last_used;
  std::vector<double> first_offsets;
  std::vector<Match> matches;
  bool all_agree = false;  // every view keeps its pose
  for (int round = 0; round < o.rounds; ++round) {
    std::map<int, ViewGeometry> current = geometry;
    for (auto& [id, g] : current) {
      g.cam_from_world = Corrected(geometry.at(id).cam_from_world, delta[id].data());
      g.k = scaled_k(id);
      g.k_inv = g.k.inverse();
    }
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<std::vector<Match>> per_track(tracks.size());
    cv::parallel_for_(cv::Range(0, static_cast<int>(tracks.size())), [&](const cv::Range& range) {
      for (int i = range.start; i < range.end; ++i) {
        // The nearest views around the point (by the angle between the rays to it).
        std::vector<std::pair<double, int>> near;
        const Eigen::Vector3d to_ref =
            (current.at(tracks[i].ref).Center() - tracks[i].point).normalized();
        for (int id : ids) {
          if (id == tracks[i].ref) continue;
          const Eigen::Vector3d to_v = (current.at(id).Center() - tracks[i].point).normalized();
          near.emplace_back(-to_ref.dot(to_v), id);
        }
        std::sort(near.begin(), near.end());
        if (static_cast<int>(near.size()) > o.views_per_point) near.resize(o.views_per_point);
        for (const auto& [key, id] : near) {
          Match m;
          // After the first adjustment the predictions are within a pixel or so.
          const int radius = round == 0 ? o.search_radius : std::min(o.search_radius, 2);
          if (MatchTrack(tracks[i], current.at(tracks[i].ref), current.at(id), o, radius, &m)) {
            m.track = i;
            m.view = id;
            per_track[i].push_back(m);
          }
        }
      }
    });
    matches.clear();
    for (const auto& m : per_track) matches.insert(matches.end(), m.begin(), m.end());
    if (round == 0) {
      for (const Match& m : matches) first_offsets.push_back(m.offset);
    }
    const auto t1 = std::chrono::steady_clock::now();
    s.match_seconds += std::chrono::duration<double>(t1 - t0).count();
    ceres::Problem problem;
    std::vector<bool> used(tracks.size(), false);
    for (const Match& m : matches) used[m.track] = true;
    std::map<int, double> view_distance;
    std::map<int, std::vector<double>> distances;
    for (size_t i = 0; i < tracks.size(); ++i) {
      if (used[i]) distances[tracks[i].ref].push_back(tracks[i].distance);
    }
    double all_distance = 0;
    for (const Track& t : tracks) all_distance += t.distance;
    all_distance /= std::max<size_t>(1, tracks.size());
    for (int id : ids) {
      view_distance[id] = distances.count(id) ? Median(distances[id]) : all_distance;
    }
    for (size_t i = 0; i < tracks.size(); ++i) {
      if (!used[i]) continue;
      const Track& t = tracks[i];
      problem.AddResidualBlock(
          CorrectedReprojection::Create(geometry.at(t.ref).k, geometry.at(t.ref).cam_from_world,
                                        t.pixel),
          new ceres::HuberLoss(o.huber_px), delta[t.ref].data(), tracks[i].point.data(),
          focal_of(t.ref));
    }
    for (const Match& m : matches) {
      problem.AddResidualBlock(
          CorrectedReprojection::Create(geometry.at(m.view).k, geometry.at(m.view).cam_from_world,
                                        m.pixel),
          new ceres::HuberLoss(o.huber_px), delta[m.view].data(), tracks[m.track].point.data(),
          focal_of(m.view));
    }
    for (int id : ids) {
      if (!problem.HasParameterBlock(delta[id].data())) continue;
      problem.AddResidualBlock(
          CorrectionPrior::Create(o.rotation_prior_deg * M_PI / 180,
                                  o.translation_prior_fraction * view_distance[id]),
          nullptr, delta[id].data());
    }
    for (auto& [camera, scale] : focal) {
      if (!problem.HasParameterBlock(&scale)) continue;
      if (!refines_focal(camera)) {
        problem.SetParameterBlockConstant(&scale);
      } else {
        problem.SetParameterLowerBound(&scale, 0, 1 - 2 * o.max_focal_change);
        problem.SetParameterUpperBound(&scale, 0, 1 + 2 * o.max_focal_change);
      }
    }
    ceres::Solver::Options solver;
    solver.linear_solver_type = ceres::DENSE_SCHUR;
    solver.max_num_iterations = 30;
    solver.num_threads = 1;  // threaded Schur sums differ in the last bits from run to run
    solver.logging_type = ceres::SILENT;
    ceres::Solver::Summary result;
    // Each view's observations' reprojection errors under the current poses and points.
    const auto view_residuals = [&]() {
      std::map<int, std::vector<double>> r;
      const auto add = [&](int view, const Eigen::Vector3d& point, const Eigen::Vector2d& pixel) {
        const Rigid3d pose = Corrected(geometry.at(view).cam_from_world, delta[view].data());
        const Eigen::Vector3d q = scaled_k(view) * (pose * point);
        r[view].push_back((q.head<2>() / q.z() - pixel).norm());
      };
      for (size_t i = 0; i < tracks.size(); ++i) {
        if (used[i]) add(tracks[i].ref, tracks[i].point, tracks[i].pixel);
      }
      for (const Match& m : matches) add(m.view, tracks[m.track].point, m.pixel);
      return r;
    };
    if (round == 0 && problem.NumResidualBlocks() > 0 && o.agree_px > 0 && !o.refine_focal) {
      // The points alone first: where they then explain every view's observations to within
      // agree_px, the views already agree with the photos, and moving them would fit the
      // matches' own small bias instead (the scan's exact cameras: 0.075 px with the points
      // alone, and the poses, adjusted anyway, moved by 0.06 degrees).
      // With the views held, each point is a problem of its own: solved a point per core (the
      // whole problem took a second of one core on the shared scan). Each has its own copies
      // of its views' corrections and focal scales, held constant.
      std::vector<Eigen::Vector3d> points;
      for (const Track& t : tracks) points.push_back(t.point);
      ceres::Solver::Options one_point = solver;
      one_point.linear_solver_type = ceres::DENSE_QR;
      cv::parallel_for_(cv::Range(0, static_cast<int>(tracks.size())), [&](const cv::Range& range) {
        for (int i = range.start; i < range.end; ++i) {
          if (!used[i]) continue;
          ceres::Problem one;
          std::map<int, std::array<double, 6>> held_delta;
          std::map<int, double> held_focal;
          const auto add = [&](int view, const Eigen::Vector2d& pixel) {
            double* d = held_delta.emplace(view, delta.at(view)).first->second.data();
            double* f = &held_focal.emplace(view, *focal_of(view)).first->second;
            one.AddResidualBlock(CorrectedReprojection::Create(
                                     geometry.at(view).k, geometry.at(view).cam_from_world, pixel),
                                 new ceres::HuberLoss(o.huber_px), d, tracks[i].point.data(), f);
            one.SetParameterBlockConstant(d);
            one.SetParameterBlockConstant(f);
          };
          add(tracks[i].ref, tracks[i].pixel);
          for (const Match& m : per_track[i]) add(m.view, m.pixel);
          ceres::Solver::Summary summary;
          ceres::Solve(one_point, &one, &summary);
        }
      });
      std::vector<double> all;
      for (const auto& [id, r] : view_residuals()) {
        all.insert(all.end(), r.begin(), r.end());
        if (static_cast<int>(r.size()) >= 30 && Median(r) <= o.agree_px) ++s.agreeing;
      }
      s.points_only_residual_px = Median(all);
      all_agree = s.agreeing == static_cast<int>(ids.size());
      if (!all_agree) {
        // Then every view is adjusted, from where the points were (holding the agreeing views
        // took the frame from them: on the Buddha's reference cameras, 15 of 28 views agreed,
        // and held they cost 0.08 dB of held-out PSNR).
        for (size_t i = 0; i < tracks.size(); ++i) tracks[i].point = points[i];
      }
    }
    if (!all_agree && problem.NumResidualBlocks() > 0) ceres::Solve(solver, &problem, &result);
    s.adjust_seconds +=
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
    std::vector<double> residuals;
    for (const Match& m : matches) {
      const Rigid3d pose = Corrected(geometry.at(m.view).cam_from_world, delta[m.view].data());
      const Eigen::Vector3d q = scaled_k(m.view) * (pose * tracks[m.track].point);
      residuals.push_back((q.head<2>() / q.z() - m.pixel).norm());
    }
    s.residual_median_px = Median(residuals);
    s.points = static_cast<int>(std::count(used.begin(), used.end(), true));
    last_used = used;
    s.observations = static_cast<int>(matches.size());
    if (all_agree) break;
  }
  s.offset_median_px = Median(first_offsets);
  std::map<int, int> per_view;
  std::map<int, std::vector<double>> distances;
  for (const Match& m : matches) ++per_view[m.view];
  for (const Track& t : tracks) distances[t.ref].push_back(t.distance);
  std::vector<double> rotations, translations;
  for (int id : ids) {
    const auto& d = delta[id];
    const double angle = Eigen::Vector3d(d[0], d[1], d[2]).norm() * 180 / M_PI;
    const double shift = Eigen::Vector3d(d[3], d[4], d[5]).norm();
    const double distance = distances.count(id) ? Median(distances[id]) : 0;
    const double focal_change = std::abs(*focal_of(id) - 1);
    if (per_view[id] < 30 || angle > o.max_rotation_deg ||
        !(shift <= o.max_translation_fraction * distance) ||
        !(focal_change <= o.max_focal_change)) {
      LogDebug("depth: photometric refinement leaves ", model.images.at(id).name, " (",
               per_view[id], " matches, correction ", angle, " deg, ", shift, ", focal length ",
               1 + focal_change, ")");
      continue;
    }
    if (all_agree) continue;
    out[id] = Corrected(geometry.at(id).cam_from_world, d.data());
    const int camera = model.images.at(id).camera_id;
    if (refines_focal(camera)) result.focal_scale[camera] = focal[camera];
  }
  // The adjustment's common motion (what its weak priors left to drift) is taken out: the
  // similarity that puts the adjusted points back onto where the coarse surface had them, so
  // the subject keeps its place and metric scale. (Camera centres would be a poor anchor: a
  // view turned and shifted together sees the face the same, so their centres move freely.)
  if (!out.empty() && s.points >= 10) {
    Eigen::Matrix3Xd from(3, s.points), to(3, s.points);
    int k = 0;
    for (size_t i = 0; i < tracks.size(); ++i) {
      if (!last_used[i]) continue;
      from.col(k) = tracks[i].point;
      to.col(k) = initial_points[i];
      ++k;
    }
    // Trimmed: the half of the points that moved least decides, so that one view that was
    // wrong does not drag the frame with it.
    Sim3d sim = Sim3d::Estimate(from, to);
    for (int round = 0; round < 3; ++round) {
      std::vector<std::pair<double, int>> moved;
      for (int i = 0; i < from.cols(); ++i) {
        moved.emplace_back((sim * Eigen::Vector3d(from.col(i)) - to.col(i)).norm(), i);
      }
      std::sort(moved.begin(), moved.end());
      const int keep = std::max(10, static_cast<int>(moved.size()) / 2);
      Eigen::Matrix3Xd f(3, keep), t(3, keep);
      for (int i = 0; i < keep; ++i)
        f.col(i) = from.col(moved[i].second), t.col(i) = to.col(moved[i].second);
      sim = Sim3d::Estimate(f, t);
      if (round == 2 && out.size() >= 3) {
        // The scale from the spread of the camera centres, which the subject's coarse depth
        // (smoothed at a third of the size) would bias; the rigid part from the points.
        std::vector<Eigen::Vector3d> before, after;
        for (const auto& [id, pose] : out) {
          before.push_back(geometry.at(id).Center());
          after.push_back(pose.Inverse().translation);
        }
        const auto spread = [](const std::vector<Eigen::Vector3d>& c) {
          Eigen::Vector3d mean = Eigen::Vector3d::Zero();
          for (const auto& p : c) mean += p;
          mean /= static_cast<double>(c.size());
          double sum = 0;
          for (const auto& p : c) sum += (p - mean).squaredNorm();
          return std::sqrt(sum / c.size());
        };
        const double scale = spread(before) / spread(after);
        const Eigen::Vector3d c_from = f.rowwise().mean(), c_to = t.rowwise().mean();
        sim.scale = scale;
        sim.translation = c_to - scale * (sim.rotation * c_from);
      }
    }
    for (auto& [id, pose] : out) {
      const Eigen::Quaterniond r = pose.rotation * sim.rotation.conjugate();
      pose = Rigid3d(r, sim.scale * pose.translation - (r * sim.translation));
    }
  }
  for (const auto& [id, pose] : out) {
    const Rigid3d& before = geometry.at(id).cam_from_world;
    rotations.push_back(pose.rotation.angularDistance(before.rotation) * 180 / M_PI);
    translations.push_back((pose.Inverse().translation - before.Inverse().translation).norm());
  }
  s.refined = static_cast<int>(out.size());
  for (const auto& [camera, scale] : result.focal_scale) {
    s.focal_scales[std::to_string(camera)] = scale;
  }
  s.rotation_median_deg = Median(rotations);
  s.translation_median = Median(translations);
  if (summary) *summary = s;
  return result;
}

}  // namespace facemvs
