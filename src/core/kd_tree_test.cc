#include "facemvs/core/kd_tree.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <utility>

namespace facemvs {
namespace {

// The k nearest by sorting every point: (squared distance, index), nearest first.
std::vector<std::pair<double, int>> BruteForce(const std::vector<Eigen::Vector3d>& points,
                                               const Eigen::Vector3d& p, int k) {
  std::vector<std::pair<double, int>> all;
  for (size_t i = 0; i < points.size(); ++i) {
    all.emplace_back((points[i] - p).squaredNorm(), static_cast<int>(i));
  }
  std::sort(all.begin(), all.end());
  all.resize(std::min(all.size(), static_cast<size_t>(k)));
  return all;
}

void ExpectSameAsBruteForce(const std::vector<Eigen::Vector3d>& points,
                            const std::vector<Eigen::Vector3d>& queries, int k, int leaf) {
  const KdTree3 tree(points, leaf);
  std::vector<int> indices;
  std::vector<double> sq;
  for (const Eigen::Vector3d& q : queries) {
    tree.Nearest(q, k, &indices, &sq);
    const auto expected = BruteForce(points, q, k);
    ASSERT_EQ(indices.size(), expected.size());
    for (size_t i = 0; i < expected.size(); ++i) {
      EXPECT_EQ(indices[i], expected[i].second) << "query " << q.transpose() << ", rank " << i;
      EXPECT_EQ(sq[i], expected[i].first);
    }
  }
}

TEST(KdTree3, MatchesBruteForce) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  std::vector<Eigen::Vector3d> points;
  // A thin, curved sheet (what depth maps give) and a few far clusters.
  for (int i = 0; i < 3000; ++i) {
    const double x = n(rng), y = n(rng);
    points.emplace_back(x, y, 0.1 * x * x + 0.001 * n(rng));
  }
  for (int i = 0; i < 200; ++i) points.emplace_back(50 + 0.01 * n(rng), -20, 3 + 0.01 * n(rng));
  std::vector<Eigen::Vector3d> queries(points.begin(), points.begin() + 300);
  for (int i = 0; i < 100; ++i) queries.emplace_back(3 * n(rng), 3 * n(rng), 3 * n(rng));
  queries.emplace_back(1e6, -1e6, 0);  // far outside
  for (int k : {1, 8, 25}) {
    for (int leaf : {1, 12}) ExpectSameAsBruteForce(points, queries, k, leaf);
  }
}

// A set large enough that its two halves are built on two threads, with duplicates across
// the split: the same answers as brute force.
TEST(KdTree3, LargeSetBuiltInHalves) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Eigen::Vector3d> points;
  for (int i = 0; i < 150000; ++i) points.emplace_back(u(rng), 0.5 * u(rng), 0.01 * u(rng));
  for (int i = 0; i < 2000; ++i) points.emplace_back(0, 0.25 * u(rng), 0);  // on the median
  std::vector<Eigen::Vector3d> queries;
  for (int i = 0; i < 40; ++i) queries.emplace_back(1e-3 * u(rng), 0.5 * u(rng), 0);
  for (int i = 0; i < 40; ++i) queries.push_back(points[i * 3701 % points.size()]);
  ExpectSameAsBruteForce(points, queries, 8, 12);
}

TEST(KdTree3, TiesDuplicatesAndSmallSets) {
  // A lattice: many equal distances, and every point twice.
  std::vector<Eigen::Vector3d> points;
  for (int x = 0; x < 6; ++x) {
    for (int y = 0; y < 6; ++y) {
      for (int z = 0; z < 3; ++z) points.emplace_back(x, y, z), points.emplace_back(x, y, z);
    }
  }
  std::vector<Eigen::Vector3d> queries = {{2, 2, 1}, {2.5, 2.5, 1}, {0, 0, 0}, {-3, 7, 1}};
  for (int k : {1, 4, 9, 30}) ExpectSameAsBruteForce(points, queries, k, 4);
  // More neighbours asked for than there are points; one point; none.
  const std::vector<Eigen::Vector3d> three(points.begin(), points.begin() + 3);
  ExpectSameAsBruteForce(three, queries, 8, 12);
  ExpectSameAsBruteForce({Eigen::Vector3d(1, 2, 3)}, queries, 2, 12);
  const std::vector<Eigen::Vector3d> none;
  const KdTree3 empty(none);
  std::vector<int> indices = {7};
  std::vector<double> sq = {1};
  empty.Nearest(Eigen::Vector3d::Zero(), 3, &indices, &sq);
  EXPECT_TRUE(indices.empty() && sq.empty());
}

}  // namespace
}  // namespace facemvs
