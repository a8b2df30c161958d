#include "facemvs/core/subject.h"

#include <Eigen/Dense>
#include <algorithm>
#include <numeric>
#include <random>

#include "facemvs/core/error.h"

namespace facemvs {
namespace {

// Root mean square distance from the centroid.
double Spread(const std::vector<Eigen::Vector3d>& points) {
  if (points.empty()) return 0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : points) mean += p;
  mean /= static_cast<double>(points.size());
  double sum = 0;
  for (const auto& p : points) sum += (p - mean).squaredNorm();
  return std::sqrt(sum / points.size());
}

// The median distance of the points from their coordinate-wise median.
double MedianRadius(const std::vector<Eigen::Vector3d>& points) {
  Eigen::Vector3d median;
  for (int k = 0; k < 3; ++k) {
    std::vector<double> c;
    for (const auto& p : points) c.push_back(p[k]);
    std::nth_element(c.begin(), c.begin() + c.size() / 2, c.end());
    median[k] = c[c.size() / 2];
  }
  std::vector<double> r;
  for (const auto& p : points) r.push_back((p - median).norm());
  std::nth_element(r.begin(), r.begin() + r.size() / 2, r.end());
  return r[r.size() / 2];
}

// Indices of the points off the support plane, on the subject's side; all of them when no
// plane holds enough points or the plane is no wider than the rest (a slice of the subject).
std::vector<size_t> OffSupportPlane(const std::vector<Eigen::Vector3d>& points,
                                    const SubjectOptions& o) {
  std::vector<size_t> all(points.size());
  std::iota(all.begin(), all.end(), 0);
  const double tolerance = o.plane_tolerance * MedianRadius(points);
  std::mt19937 rng(12345);  // deterministic RANSAC
  std::uniform_int_distribution<size_t> pick(0, points.size() - 1);
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();
  double offset = 0;
  size_t best = 0;
  for (int it = 0; it < 500; ++it) {
    const Eigen::Vector3d a = points[pick(rng)], b = points[pick(rng)], c = points[pick(rng)];
    Eigen::Vector3d n = (b - a).cross(c - a);
    if (n.norm() < 1e-12) continue;
    n.normalize();
    const double d = -n.dot(a);
    size_t count = 0;
    for (const auto& p : points) count += std::abs(n.dot(p) + d) <= tolerance;
    if (count > best) best = count, normal = n, offset = d;
  }
  if (best < o.min_plane_fraction * points.size()) return all;
  // Least squares over the inliers, twice: RANSAC's three points are noisy.
  for (int refit = 0; refit < 2; ++refit) {
    std::vector<Eigen::Vector3d> inliers;
    for (const auto& p : points) {
      if (std::abs(normal.dot(p) + offset) <= tolerance) inliers.push_back(p);
    }
    if (inliers.size() < 3) break;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const auto& p : inliers) mean += p;
    mean /= static_cast<double>(inliers.size());
    Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
    for (const auto& p : inliers) scatter += (p - mean) * (p - mean).transpose();
    normal = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(scatter).eigenvectors().col(0);
    offset = -normal.dot(mean);
  }
  // The subject stands on the side where most of the other points are; the plane's own
  // points reach a few tolerances either side of it.
  int above = 0, below = 0;
  for (const auto& p : points) {
    const double s = normal.dot(p) + offset;
    above += s > o.cut_tolerances * tolerance;
    below += s < -o.cut_tolerances * tolerance;
  }
  const double side = above >= below ? 1 : -1;
  std::vector<size_t> kept;
  std::vector<Eigen::Vector3d> kept_points, plane_points;
  for (size_t i = 0; i < points.size(); ++i) {
    const double s = side * (normal.dot(points[i]) + offset);
    if (s > o.cut_tolerances * tolerance) {
      kept.push_back(i);
      kept_points.push_back(points[i]);
    } else if (std::abs(s) <= tolerance) {
      plane_points.push_back(points[i]);
    }
  }
  // A support reaches beyond what stands on it.
  if (o.keep_narrow_support && Spread(plane_points) < 1.5 * Spread(kept_points)) return all;
  return kept;
}

}  // namespace

Frusta::Frusta(const SparseModel& model) {
  for (const auto& [id, image] : model.images) {
    const Camera& camera = model.CameraOf(image);
    cameras_.push_back({camera.CalibrationMatrix(), image.cam_from_world.rotation.toRotationMatrix(),
                        image.cam_from_world.translation, camera.width, camera.height});
  }
}

double Frusta::Fraction(const Eigen::Vector3d& p) const {
  if (cameras_.empty()) return 0;
  int inside = 0;
  for (const Pinhole& c : cameras_) {
    const Eigen::Vector3d q = c.r * p + c.t;
    if (q.z() <= 0) continue;
    const Eigen::Vector3d px = c.k * q / q.z();
    inside += px.x() >= 0 && px.y() >= 0 && px.x() < c.width && px.y() < c.height;
  }
  return static_cast<double>(inside) / cameras_.size();
}

void SubjectOptions::Check() const {
  if (!(min_frustum_fraction >= 0 && min_frustum_fraction <= 1) ||
      !(min_plane_fraction > 0 && min_plane_fraction <= 1) || !(plane_tolerance > 0) ||
      !(cut_tolerances >= 1)) {
    ThrowError(
        "Subject options: fractions must be in (0, 1], tolerances positive (the cut at least "
        "one).");
  }
}

std::vector<int64_t> SubjectPointIds(const SparseModel& model, const SubjectOptions& o) {
  o.Check();
  const Frusta frusta(model);
  std::vector<int64_t> ids;
  std::vector<Eigen::Vector3d> points;
  for (const auto& [id, p] : model.points3D) {
    if (frusta.Fraction(p.xyz) >= o.min_frustum_fraction) {
      ids.push_back(id);
      points.push_back(p.xyz);
    }
  }
  if (points.size() < 20) return ids;
  std::vector<int64_t> out;
  for (size_t i : OffSupportPlane(points, o)) out.push_back(ids[i]);
  return out;
}

}  // namespace facemvs
