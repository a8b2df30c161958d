#include "facemvs/core/point_grid.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <set>

namespace facemvs {
namespace {

// Points on both sides of every axis (negative cells share the key's bits with positive ones
// only 2^21 cells apart), against brute force.
std::vector<Eigen::Vector3d> RandomPoints(int n, double extent, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-extent, extent);
  std::vector<Eigen::Vector3d> points(n);
  for (auto& p : points) p = Eigen::Vector3d(u(rng), u(rng), u(rng));
  return points;
}

TEST(PointGrid, NearestAndWithinMatchBruteForce) {
  const std::vector<Eigen::Vector3d> points = RandomPoints(20000, 0.1, 1);
  const double cell = 0.004;
  const PointGrid grid(points, cell);
  const std::vector<Eigen::Vector3d> queries = RandomPoints(500, 0.11, 2);
  int exact = 0;
  for (const Eigen::Vector3d& q : queries) {
    int truth = -1;
    double truth_d = 1e300;
    for (size_t i = 0; i < points.size(); ++i) {
      const double d = (points[i] - q).norm();
      if (d < truth_d) truth_d = d, truth = static_cast<int>(i);
    }
    double d = 0;
    const int found = grid.Nearest(q, 2, &d);
    if (truth_d <= 2 * cell) {
      // Within the searched rings: the nearest point itself.
      ASSERT_EQ(found, truth) << q.transpose();
      EXPECT_DOUBLE_EQ(d, truth_d);
      ++exact;
    } else if (found >= 0) {
      EXPECT_GE(d, truth_d);
      EXPECT_DOUBLE_EQ(d, (points[found] - q).norm());
    }
    const double radius = 0.006;
    std::set<int> within, brute;
    grid.Within(q, radius, [&](int i) { within.insert(i); });
    for (size_t i = 0; i < points.size(); ++i) {
      if ((points[i] - q).norm() <= radius) brute.insert(static_cast<int>(i));
    }
    EXPECT_EQ(within, brute) << q.transpose();
  }
  EXPECT_GT(exact, 250);  // most queries have a point within two cells
}

TEST(PointGrid, EmptyAndFarQueries) {
  const std::vector<Eigen::Vector3d> none;
  const PointGrid empty(none, 0.01);
  double d = 0;
  EXPECT_EQ(empty.Nearest(Eigen::Vector3d::Zero(), 3, &d), -1);
  const std::vector<Eigen::Vector3d> one = {Eigen::Vector3d(1, 1, 1)};
  const PointGrid grid(one, 0.01);
  EXPECT_EQ(grid.Nearest(Eigen::Vector3d(-1, -1, -1), 3, &d), -1);  // beyond the rings
  EXPECT_EQ(grid.Nearest(Eigen::Vector3d(1.015, 1, 1), 2, &d), 0);
  EXPECT_NEAR(d, 0.015, 1e-12);
}

}  // namespace
}  // namespace facemvs
