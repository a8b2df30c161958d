#include "face_sfm_costs.h"

#include <gtest/gtest.h>

#include <random>

namespace facemvs::sfm_internal {
namespace {

// The same residual, differentiated automatically through all 30 parameters.
struct AutoDeformed {
  ReprojectionCost rigid;
  DeformedReprojectionCost::Basis basis;
  template <typename T>
  bool operator()(const T* pose, const T* point, const T* focal, const T* delta, T* r) const {
    T moved[3];
    for (int i = 0; i < 3; ++i) {
      moved[i] = point[i];
      for (int k = 0; k < kExpression; ++k) moved[i] += T(basis(i, k)) * delta[k];
    }
    return rigid(pose, moved, focal, r);
  }
};

TEST(FaceSfmCosts, DeformedJacobiansMatchAutomaticDifferentiation) {
  std::mt19937 rng(5);
  std::normal_distribution<double> g;
  const Pinhole k{2200, 2200, 800, 600};
  for (int trial = 0; trial < 20; ++trial) {
    DeformedReprojectionCost::Basis basis;
    for (int i = 0; i < basis.size(); ++i) basis.data()[i] = 0.004 * g(rng);
    const Eigen::Vector2d uv(800 + 300 * g(rng), 600 + 200 * g(rng));
    const double sigma = 1 + std::abs(g(rng));
    double pose[6] = {0.3 * g(rng),  0.3 * g(rng),  0.3 * g(rng),
                      0.02 * g(rng), 0.02 * g(rng), 0.6 + 0.05 * g(rng)};
    double point[3] = {0.05 * g(rng), 0.05 * g(rng), 0.05 * g(rng)};
    double focal = 1 + 0.05 * g(rng);
    double delta[kExpression];
    for (double& d : delta) d = 0.1 * g(rng);
    const double* parameters[4] = {pose, point, &focal, delta};

    std::unique_ptr<ceres::CostFunction> analytic(
        DeformedReprojectionCost::Create(k, uv, sigma, basis));
    ceres::AutoDiffCostFunction<AutoDeformed, 2, 6, 3, 1, kExpression> automatic(
        new AutoDeformed{ReprojectionCost(k, uv, sigma), basis});
    const int sizes[4] = {6, 3, 1, kExpression};
    double r_a[2], r_b[2];
    std::vector<std::vector<double>> j_a(4), j_b(4);
    double *jp_a[4], *jp_b[4];
    for (int b = 0; b < 4; ++b) {
      j_a[b].assign(2 * sizes[b], 0), j_b[b].assign(2 * sizes[b], 0);
      jp_a[b] = j_a[b].data(), jp_b[b] = j_b[b].data();
    }
    ASSERT_TRUE(analytic->Evaluate(parameters, r_a, jp_a));
    ASSERT_TRUE(automatic.Evaluate(parameters, r_b, jp_b));
    EXPECT_NEAR(r_a[0], r_b[0], 1e-9);
    EXPECT_NEAR(r_a[1], r_b[1], 1e-9);
    for (int b = 0; b < 4; ++b) {
      for (int i = 0; i < 2 * sizes[b]; ++i) {
        EXPECT_NEAR(j_a[b][i], j_b[b][i], 1e-9 * (1 + std::abs(j_b[b][i])))
            << "trial " << trial << " block " << b << " entry " << i;
      }
    }
    // Jacobians of some blocks only (Ceres asks for those of free blocks), and none.
    double* some[4] = {nullptr, jp_a[1], nullptr, jp_a[3]};
    ASSERT_TRUE(analytic->Evaluate(parameters, r_a, some));
    for (int i = 0; i < 2 * kExpression; ++i)
      EXPECT_NEAR(j_a[3][i], j_b[3][i], 1e-9 * (1 + std::abs(j_b[3][i])));
    ASSERT_TRUE(analytic->Evaluate(parameters, r_a, nullptr));
    EXPECT_NEAR(r_a[0], r_b[0], 1e-9);
  }
}

// With no change of expression the deformed cost is the rigid one.
TEST(FaceSfmCosts, ZeroChangeIsRigid) {
  const Pinhole k{1000, 1000, 400, 300};
  DeformedReprojectionCost::Basis basis = DeformedReprojectionCost::Basis::Constant(0.01);
  const Eigen::Vector2d uv(420, 310);
  double pose[6] = {0.1, 0.2, -0.1, 0.01, 0.02, 0.5}, point[3] = {0.01, -0.02, 0.03}, focal = 1;
  double delta[kExpression] = {};
  const double* deformed[4] = {pose, point, &focal, delta};
  const double* rigid[3] = {pose, point, &focal};
  std::unique_ptr<ceres::CostFunction> a(DeformedReprojectionCost::Create(k, uv, 2, basis));
  std::unique_ptr<ceres::CostFunction> b(ReprojectionCost::Create(k, uv, 2));
  double ra[2], rb[2];
  ASSERT_TRUE(a->Evaluate(deformed, ra, nullptr));
  ASSERT_TRUE(b->Evaluate(rigid, rb, nullptr));
  EXPECT_DOUBLE_EQ(ra[0], rb[0]);
  EXPECT_DOUBLE_EQ(ra[1], rb[1]);
  // A change of expression moves the point by basis * delta: 1 cm along each axis at about
  // 0.5 m, 20 px, 10 after sigma 2.
  delta[0] = 1;
  ASSERT_TRUE(a->Evaluate(deformed, ra, nullptr));
  EXPECT_GT(std::abs(ra[0] - rb[0]) + std::abs(ra[1] - rb[1]), 5);
}

}  // namespace
}  // namespace facemvs::sfm_internal
