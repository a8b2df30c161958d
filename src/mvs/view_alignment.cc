#include "facemvs/mvs/view_alignment.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>

#include "facemvs/core/error.h"
#include "facemvs/core/kd_tree.h"
#include "view_selection.h"

namespace facemvs {
namespace {

// The small motion p -> p + w x (p - c) + t as a rigid transform.
Rigid3d SmallMotion(const Eigen::Vector3d& w, const Eigen::Vector3d& t, const Eigen::Vector3d& c) {
  Rigid3d m;
  const double angle = w.norm();
  if (angle > 1e-15) m.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(angle, w / angle));
  m.translation = c - m.rotation * c + t;
  return m;
}

}  // namespace

void ViewAlignmentOptions::Check() const {
  if (iterations < 1 || !(max_distance_spacings > 0) || !(max_rotation_deg > 0) ||
      !(max_translation_fraction > 0) || max_points_per_view < 0) {
    ThrowError("View alignment options must be positive.");
  }
}

std::map<int, Rigid3d> AlignViews(const SparseModel& model, const std::map<int, ViewCloud>& clouds,
                                  const ViewAlignmentOptions& o, ViewAlignmentSummary* summary) {
  o.Check();
  std::map<int, Rigid3d> corrections;
  for (const auto& [id, image] : model.images) corrections[id] = Rigid3d();
  std::vector<int> ids;
  for (const auto& [id, cloud] : clouds) {
    if (cloud.points.size() >= 50 && model.images.count(id)) ids.push_back(id);
  }
  ViewAlignmentSummary s;
  s.views = static_cast<int>(ids.size());
  if (ids.size() < 2) {
    if (summary) *summary = s;
    return corrections;
  }
  const int n = static_cast<int>(ids.size());
  // Each view's queries: all its points, or every k-th of a large cloud. Every point stays a
  // partner, so a query's nearest one is as close as at full density (a far partner's plane
  // misses a curved surface by d^2 / 2R, the same sign all over a convex face).
  std::vector<size_t> every(n, 1);
  for (int v = 0; v < n; ++v) {
    const size_t m = clouds.at(ids[v]).points.size(), cap = o.max_points_per_view;
    if (cap > 0 && m > cap) every[v] = (m + cap - 1) / cap;
    s.points += (m + every[v] - 1) / every[v];
  }
  // Camera-to-world of every view, and the scene centre (the motions turn about it).
  std::vector<Rigid3d> world_from_cam(n);
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  size_t count = 0;
  std::vector<double> depth_median(n);
  for (int v = 0; v < n; ++v) {
    world_from_cam[v] = model.images.at(ids[v]).cam_from_world.Inverse();
    std::vector<double> z;
    for (const auto& p : clouds.at(ids[v]).points) {
      center += world_from_cam[v] * p;
      z.push_back(p.z());
    }
    count += clouds.at(ids[v]).points.size();
    depth_median[v] = Median(z);
  }
  center /= static_cast<double>(count);
  // Motion parameters (w, t) about the centre, per view.
  std::vector<Eigen::Matrix<double, 6, 1>> motion(n, Eigen::Matrix<double, 6, 1>::Zero());
  const auto current = [&](int v) {
    return SmallMotion(motion[v].head<3>(), motion[v].tail<3>(), center);
  };
  double spacing = 0;
  for (int it = 0; it < o.iterations; ++it) {
    // All views' points and normals in the world, as the corrections so far place them.
    std::vector<Eigen::Vector3d> points, normals;
    std::vector<int> owner;
    std::vector<size_t> queries;
    points.reserve(count), normals.reserve(count), owner.reserve(count);
    queries.reserve(s.points);
    for (int v = 0; v < n; ++v) {
      const Rigid3d to_world = current(v) * world_from_cam[v];
      const Eigen::Matrix3d r = to_world.rotation.toRotationMatrix();
      const ViewCloud& c = clouds.at(ids[v]);
      for (size_t i = 0; i < c.points.size(); ++i) {
        if (i % every[v] == 0) queries.push_back(points.size());
        points.push_back(to_world * c.points[i]);
        normals.push_back(r * c.normals[i]);
        owner.push_back(v);
      }
    }
    const KdTree3 tree(points);
    // Each query's nearest point of another view, among its 8 nearest.
    constexpr int kNeighbours = 8;
    std::vector<int> partner(points.size(), -1);
    std::vector<double> distance(points.size(), 0);
    cv::parallel_for_(cv::Range(0, static_cast<int>(queries.size())), [&](const cv::Range& range) {
      std::vector<int> near;
      std::vector<double> sq;
      for (int q = range.start; q < range.end; ++q) {
        const size_t i = queries[q];
        tree.Nearest(points[i], kNeighbours, &near, &sq);
        for (size_t k = 0; k < near.size(); ++k) {
          if (owner[near[k]] != owner[i]) {
            partner[i] = near[k];
            distance[i] = std::sqrt(sq[k]);
            break;
          }
        }
      }
    });
    if (it == 0) {
      std::vector<double> d;
      for (const size_t i : queries) {
        if (partner[i] >= 0) d.push_back(distance[i]);
      }
      spacing = Median(d);
      if (!(spacing > 0)) break;
    }
    // Point-to-plane residuals against the partners' planes, per view.
    const auto residual = [&](size_t i) {
      return (points[i] - points[partner[i]]).dot(normals[partner[i]]);
    };
    const auto paired = [&](size_t i) {
      return partner[i] >= 0 && distance[i] <= o.max_distance_spacings * spacing;
    };
    std::vector<std::vector<double>> residuals(n);
    for (const size_t i : queries) {
      if (paired(i)) residuals[owner[i]].push_back(residual(i));
    }
    std::vector<double> all;
    for (const auto& r : residuals) all.insert(all.end(), r.begin(), r.end());
    std::vector<double> magnitudes;
    for (double r : all) magnitudes.push_back(std::abs(r));
    const double robust = 3 * 1.4826 * Median(magnitudes) + 1e-12;
    if (it == 0) s.residual_before = Median(magnitudes);
    // One Gauss-Newton step per view against the others as they are (a Jacobi sweep).
    std::vector<Eigen::Matrix<double, 6, 1>> step(n, Eigen::Matrix<double, 6, 1>::Zero());
    std::vector<Eigen::Matrix<double, 6, 6>> normal_matrix(n, Eigen::Matrix<double, 6, 6>::Zero());
    std::vector<Eigen::Matrix<double, 6, 1>> rhs(n, Eigen::Matrix<double, 6, 1>::Zero());
    for (const size_t i : queries) {
      if (!paired(i)) continue;
      const double r = residual(i);
      if (std::abs(r) > robust) continue;
      const Eigen::Vector3d& nq = normals[partner[i]];
      Eigen::Matrix<double, 6, 1> j;
      j << (points[i] - center).cross(nq), nq;
      normal_matrix[owner[i]] += j * j.transpose();
      rhs[owner[i]] += j * r;
    }
    for (int v = 0; v < n; ++v) {
      Eigen::Matrix<double, 6, 6> a = normal_matrix[v];
      // A little damping: planar or thin views leave some motions unconstrained.
      a += 1e-6 * (a.trace() / 6 + 1e-12) * Eigen::Matrix<double, 6, 6>::Identity();
      step[v] = -a.ldlt().solve(rhs[v]);
    }
    // The views move together by nothing: the frame stays the cameras'.
    Eigen::Matrix<double, 6, 1> mean = Eigen::Matrix<double, 6, 1>::Zero();
    for (int v = 0; v < n; ++v) mean += step[v];
    mean /= n;
    for (int v = 0; v < n; ++v) motion[v] += step[v] - mean;
    if (it == o.iterations - 1) s.residual_after = Median(magnitudes);
  }
  std::vector<double> rotations, translations;
  for (int v = 0; v < n; ++v) {
    const double angle = motion[v].head<3>().norm() * 180 / M_PI;
    const double shift = motion[v].tail<3>().norm();
    if (angle > o.max_rotation_deg || shift > o.max_translation_fraction * depth_median[v]) continue;
    corrections[ids[v]] = current(v);
    rotations.push_back(angle);
    translations.push_back(shift);
  }
  s.aligned = static_cast<int>(rotations.size());
  s.rotation_median_deg = Median(rotations);
  s.translation_median = Median(translations);
  if (summary) *summary = s;
  return corrections;
}

}  // namespace facemvs
