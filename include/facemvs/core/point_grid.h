// Points hashed into cubic cells, for nearest-point and radius queries.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <unordered_map>
#include <vector>

namespace facemvs {

class PointGrid {
 public:
  // Keeps a reference to `points`, which must outlive the grid.
  PointGrid(const std::vector<Eigen::Vector3d>& points, double cell)
      : points_(points), cell_(cell) {
    for (size_t i = 0; i < points.size(); ++i) {
      cells_[Key(Cell(points[i]))].push_back(static_cast<int>(i));
    }
  }
  // Nearest point within `rings` cells of p's cell, or -1.
  int Nearest(const Eigen::Vector3d& p, int rings, double* distance) const {
    int best = -1;
    double best_sq = 1e300;
    ForPointsNear(p, rings, [&](int i) {
      const double sq = (points_[i] - p).squaredNorm();
      if (sq < best_sq) best_sq = sq, best = i;
    });
    *distance = std::sqrt(best_sq);
    return best;
  }
  // Calls f(i) for every point within `radius` of p.
  template <typename F>
  void Within(const Eigen::Vector3d& p, double radius, F f) const {
    ForPointsNear(p, static_cast<int>(std::ceil(radius / cell_)), [&](int i) {
      if ((points_[i] - p).squaredNorm() <= radius * radius) f(i);
    });
  }

 private:
  // Calls f(i) for the points of the cells within `rings` of p's cell.
  template <typename F>
  void ForPointsNear(const Eigen::Vector3d& p, int rings, F f) const {
    const Eigen::Vector3i c = Cell(p);
    for (int dz = -rings; dz <= rings; ++dz) {
      for (int dy = -rings; dy <= rings; ++dy) {
        for (int dx = -rings; dx <= rings; ++dx) {
          const auto it = cells_.find(Key(c + Eigen::Vector3i(dx, dy, dz)));
          if (it == cells_.end()) continue;
          for (int i : it->second) f(i);
        }
      }
    }
  }
  Eigen::Vector3i Cell(const Eigen::Vector3d& p) const {
    return (p / cell_).array().floor().cast<int>();
  }
  static int64_t Key(const Eigen::Vector3i& c) {
    return (int64_t(c.x() & 0x1FFFFF) << 42) | (int64_t(c.y() & 0x1FFFFF) << 21) |
           int64_t(c.z() & 0x1FFFFF);
  }
  const std::vector<Eigen::Vector3d>& points_;
  double cell_;
  std::unordered_map<int64_t, std::vector<int>> cells_;
};

}  // namespace facemvs
