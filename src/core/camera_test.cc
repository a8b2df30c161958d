#include "facemvs/core/camera.h"
#include "facemvs/core/undistort.h"

#include <gtest/gtest.h>

#include <random>

#include "facemvs/core/error.h"
#include "facemvs/core/rigid.h"

namespace facemvs {
namespace {

Camera MakeCamera(CameraModel model) {
  Intrinsics k;
  k.fx = k.fy = 960;
  k.cx = 401.3, k.cy = 297.8;
  switch (model) {
    case CameraModel::kSimpleRadial: k.k1 = -0.12; break;
    case CameraModel::kRadial: k.k1 = -0.1, k.k2 = 0.03; break;
    case CameraModel::kOpenCV: k.fy = 955, k.k1 = -0.1, k.k2 = 0.02, k.p1 = 1e-3, k.p2 = -5e-4; break;
    case CameraModel::kFullOpenCV:
      k.fy = 955, k.k1 = -0.27, k.k2 = -0.04, k.p1 = 1.8e-3, k.p2 = -2.8e-4, k.k3 = 0.24;
      break;
    case CameraModel::kPinhole: k.fy = 950; break;
    default: break;
  }
  return Camera::Create(model, 800, 600, k);
}

class CameraModelTest : public ::testing::TestWithParam<CameraModel> {};

TEST_P(CameraModelTest, ProjectUnprojectRoundTripBelowMicroPixel) {
  const Camera camera = MakeCamera(GetParam());
  double worst = 0;
  for (int y = 0; y <= camera.height; y += 10) {
    for (int x = 0; x <= camera.width; x += 10) {
      const Eigen::Vector2d pixel(x, y);
      const Eigen::Vector2d back = camera.ImgFromCam(camera.CamFromImg(pixel));
      worst = std::max(worst, (back - pixel).norm());
    }
  }
  EXPECT_LT(worst, 1e-6) << CameraModelName(GetParam());
}

TEST_P(CameraModelTest, ParamsRoundTripThroughIntrinsics) {
  const Camera camera = MakeCamera(GetParam());
  const Camera again = Camera::Create(camera.model, camera.width, camera.height,
                                      camera.GetIntrinsics());
  EXPECT_EQ(again.params, camera.params);
  EXPECT_EQ(CameraModelFromName(CameraModelName(GetParam())), GetParam());
}

INSTANTIATE_TEST_SUITE_P(AllModels, CameraModelTest,
                         ::testing::Values(CameraModel::kSimplePinhole, CameraModel::kPinhole,
                                           CameraModel::kSimpleRadial, CameraModel::kRadial,
                                           CameraModel::kOpenCV, CameraModel::kFullOpenCV));

TEST(Camera, DistortionMatchesOpenCVFormula) {
  Intrinsics k;
  k.k1 = -0.2, k.k2 = 0.05, k.p1 = 0.001, k.p2 = -0.002, k.k3 = 0.01;
  const Eigen::Vector2d u(0.3, -0.2);
  const double r2 = 0.13;
  const double radial = 1 + k.k1 * r2 + k.k2 * r2 * r2 + k.k3 * r2 * r2 * r2;
  const Eigen::Vector2d expected(0.3 * radial + 2 * k.p1 * 0.3 * -0.2 + k.p2 * (r2 + 2 * 0.09),
                                 -0.2 * radial + k.p1 * (r2 + 2 * 0.04) + 2 * k.p2 * 0.3 * -0.2);
  EXPECT_NEAR((Distort(k, u) - expected).norm(), 0, 1e-15);
}

TEST(Camera, RejectsInvalidCameras) {
  Intrinsics k;
  k.fx = 500, k.fy = 510;
  EXPECT_THROW(Camera::Create(CameraModel::kSimplePinhole, 10, 10, k), Error);
  k.fy = 500;
  k.p1 = 0.01;
  EXPECT_THROW(Camera::Create(CameraModel::kRadial, 10, 10, k), Error);
  Camera c = Camera::Create(CameraModel::kPinhole, 0, 0, Intrinsics{500, 500, 0, 0});
  EXPECT_THROW(c.Check(), Error);
}

TEST(Rigid, LookAtAndSimilarity) {
  const Eigen::Vector3d center(0.3, 0.1, 0.5), target(0, 0, 0);
  const Rigid3d cam_from_world = LookAt(center, target, Eigen::Vector3d::UnitY());
  EXPECT_NEAR((cam_from_world * center).norm(), 0, 1e-12);
  const Eigen::Vector3d t = cam_from_world * target;
  EXPECT_NEAR(t.x(), 0, 1e-12);
  EXPECT_NEAR(t.y(), 0, 1e-12);
  EXPECT_GT(t.z(), 0);
  // World up is image up, i.e. negative camera y.
  EXPECT_LT((cam_from_world.rotation * Eigen::Vector3d::UnitY()).y(), 0);

  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  Eigen::Matrix3Xd src(3, 10);
  for (int i = 0; i < 10; ++i) src.col(i) = Eigen::Vector3d(g(rng), g(rng), g(rng));
  Sim3d truth;
  truth.scale = 2.5;
  truth.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()));
  truth.translation = Eigen::Vector3d(1, -2, 0.5);
  Eigen::Matrix3Xd dst(3, 10);
  for (int i = 0; i < 10; ++i) dst.col(i) = truth * Eigen::Vector3d(src.col(i));
  const Sim3d est = Sim3d::Estimate(src, dst);
  EXPECT_NEAR(est.scale, 2.5, 1e-9);
  EXPECT_NEAR((est.translation - truth.translation).norm(), 0, 1e-9);
  EXPECT_NEAR(est.rotation.angularDistance(truth.rotation), 0, 1e-9);
  // The inverse maps dst back onto src.
  const Sim3d inverse = est.Inverse();
  for (int i = 0; i < 10; ++i) {
    EXPECT_NEAR((inverse * Eigen::Vector3d(dst.col(i)) - Eigen::Vector3d(src.col(i))).norm(), 0, 1e-9);
  }
}

TEST(Camera, CalibrationMatrixProjectsLikeThePinhole) {
  const Camera camera = Camera::Create(CameraModel::kPinhole, 800, 600, {520, 530, 401, 299.5});
  const Eigen::Vector3d p = camera.CalibrationMatrix() * Eigen::Vector3d(0.1, -0.2, 1);
  EXPECT_NEAR((p.head<2>() - camera.ImgFromCam({0.1, -0.2})).norm(), 0, 1e-12);
}

// The depth stage's refined focal lengths are read back against the sparse model's cameras:
// only a camera whose resampled copy was scaled reports a scale; distortion and centre stay.
TEST(Camera, FocalScalesOfTheDenseModel) {
  SparseModel sparse, dense;
  Intrinsics k{1300, 1300, 801, 598.5};
  k.k1 = -0.05;
  sparse.cameras[1] = Camera::Create(CameraModel::kOpenCV, 1600, 1200, k);
  sparse.cameras[2] = Camera::Create(CameraModel::kPinhole, 1600, 1200, {1250, 1250, 800, 600});
  sparse.cameras[2].camera_id = 2;
  for (const auto& [id, camera] : sparse.cameras) dense.cameras[id] = UndistortedCamera(camera, 800);
  EXPECT_TRUE(FocalScales(sparse, dense).empty());
  ScaleFocalLength(0.985, &dense.cameras.at(2));
  EXPECT_EQ(dense.cameras.at(2).camera_id, 2);
  const std::map<int, double> scales = FocalScales(sparse, dense);
  ASSERT_EQ(scales.size(), 1u);
  EXPECT_NEAR(scales.at(2), 0.985, 1e-12);
  Camera scaled = sparse.cameras.at(1);
  ScaleFocalLength(1.02, &scaled);
  const Intrinsics after = scaled.GetIntrinsics();
  EXPECT_DOUBLE_EQ(after.fx, 1326);
  EXPECT_DOUBLE_EQ(after.fy, 1326);
  EXPECT_DOUBLE_EQ(after.cx, 801);
  EXPECT_DOUBLE_EQ(after.k1, -0.05);
}

}  // namespace
}  // namespace facemvs
