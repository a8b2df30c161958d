#include "fusion_kernel.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <random>

namespace facemvs::internal {
namespace {

// Seeds scattered in front of, around and behind a camera, with normals every way (and some
// without one), 1003 of them so the vector loop leaves a tail: the AVX2 kernel and the plain
// one give the same probes to the bit, and every branch is taken.
TEST(FusionKernel, VectorAndPlainProbesAgree) {
  const Eigen::Matrix3d k = (Eigen::Matrix3d() << 800, 0, 400, 0, 800, 300, 0, 0, 1).finished();
  const Eigen::Matrix3d r =
      Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.2, 1, 0.1).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(0.05, -0.02, 0.6);
  std::vector<float> depth(800 * 600, 1.0f);
  FusionView view;
  const Eigen::Matrix3d kr = k * r;
  const Eigen::Vector3d kt = k * t, center = -(r.transpose() * t);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) view.kr[3 * i + j] = kr(i, j);
    view.kt[i] = kt[i];
    view.center[i] = center[i];
  }
  view.cols = 800, view.rows = 600, view.depth = depth.data(), view.stride = 800;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  FusionSeeds seeds;
  for (int i = 0; i < 1003; ++i) {
    const double spread = i % 3 == 0 ? 1.0 : 0.25;  // most in view, a third anywhere
    const double p[3] = {spread * u(rng), spread * u(rng), spread * u(rng)};
    Eigen::Vector3d n(u(rng), u(rng), u(rng));
    n = i % 10 == 0 ? Eigen::Vector3d::Zero() : n.normalized();
    seeds.Add(p, n.data());
  }
  FusionTests tests;
  tests.cull = true;
  tests.cos_cull = std::cos(112 * M_PI / 180);
  tests.cos_facing = std::cos(75 * M_PI / 180);
  std::vector<FusionProbe> vector_probes, plain_probes;
  const int64_t vector_culled = ProjectSeeds(seeds, view, tests, &vector_probes);
  const int64_t plain_culled = ProjectSeedsScalar(seeds, view, tests, &plain_probes);
  EXPECT_EQ(vector_culled, plain_culled);
  ASSERT_EQ(vector_probes.size(), plain_probes.size());
  int faces = 0;
  for (size_t i = 0; i < plain_probes.size(); ++i) {
    const FusionProbe &a = vector_probes[i], &b = plain_probes[i];
    ASSERT_EQ(a.seed, b.seed) << i;
    ASSERT_EQ(a.x, b.x) << i;
    ASSERT_EQ(a.y, b.y) << i;
    ASSERT_EQ(a.z, b.z) << i;  // the same bits
    ASSERT_EQ(a.faces, b.faces) << i;
    faces += b.faces;
  }
  // Against Eigen's projection, which the plain kernel spells out.
  int behind = 0, outside = 0;
  size_t next = 0;
  for (size_t i = 0; i < seeds.size(); ++i) {
    const Eigen::Vector3d p(seeds.px[i], seeds.py[i], seeds.pz[i]);
    const Eigen::Vector3d n(seeds.nx[i], seeds.ny[i], seeds.nz[i]);
    const Eigen::Vector3d to_camera = center - p;
    if (n.dot(to_camera) < tests.cos_cull * to_camera.norm()) continue;
    const Eigen::Vector3d q = kr * p + kt;
    if (q.z() <= 0) {
      ++behind;
      continue;
    }
    const double x = std::floor(q.x() / q.z()), y = std::floor(q.y() / q.z());
    if (x < 0 || y < 0 || x >= 800 || y >= 600) {
      ++outside;
      continue;
    }
    ASSERT_LT(next, plain_probes.size());
    EXPECT_EQ(plain_probes[next].seed, i);
    EXPECT_NEAR(plain_probes[next].z, q.z(), 1e-12);
    ++next;
  }
  EXPECT_EQ(next, plain_probes.size());
  std::printf("%zu probes (%d facing), %ld culled, %d behind, %d outside\n", plain_probes.size(),
              faces, static_cast<long>(plain_culled), behind, outside);
  EXPECT_GT(plain_probes.size(), 200u);
  EXPECT_GT(faces, 50);
  EXPECT_GT(static_cast<int>(plain_probes.size()) - faces, 50);
  EXPECT_GT(plain_culled, 50);
  EXPECT_GT(behind, 20);
  EXPECT_GT(outside, 50);
}

}  // namespace
}  // namespace facemvs::internal
