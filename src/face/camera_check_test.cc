// The rig check on exact geometry: landmarks of a face seen by a ring of fixed cameras, with
// a detector's noise; one camera turned by 2 degrees after calibration.
#include "facemvs/face/camera_check.h"

#include <gtest/gtest.h>

#include <random>

#include "facemvs/core/rigid.h"

namespace facemvs {
namespace {

// 68 points shaped like a face looking along +Z (eyes, nose, mouth where FaceFrame reads them).
std::map<int, Eigen::Vector3d> FacePoints() {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> x(-0.06, 0.06), y(-0.07, 0.05);
  std::map<int, Eigen::Vector3d> p;
  for (int id = 0; id < kNumLandmarks; ++id) {
    const double px = x(rng), py = y(rng);
    p[id] = Eigen::Vector3d(px, py, 0.08 - 8 * px * px);
  }
  p[30] = {0, -0.005, 0.11};
  p[36] = {-0.032, 0.03, 0.075};
  p[45] = {0.032, 0.03, 0.075};
  p[48] = {-0.025, -0.04, 0.078};
  p[54] = {0.025, -0.04, 0.078};
  return p;
}

struct Scene {
  SparseModel model;
  std::map<int, Landmarks2D> detected;
};

// Nine cameras from -60 to 60 degrees; detections are exact projections plus noise.
Scene MakeScene(int turned_view, double turned_deg) {
  Scene s;
  Intrinsics k;
  k.fx = k.fy = 1100;
  k.cx = 400, k.cy = 300;
  s.model.cameras[1] = Camera::Create(CameraModel::kPinhole, 800, 600, k);
  const auto face = FacePoints();
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0, 1.5);
  for (int i = 0; i < 9; ++i) {
    const double a = (-60 + 15 * i) * M_PI / 180;
    Image image;
    image.image_id = i + 1;
    image.camera_id = 1;
    image.name = "view_" + std::to_string(i) + ".png";
    image.cam_from_world = LookAt(0.6 * Eigen::Vector3d(std::sin(a), 0.05, std::cos(a)),
                                  Eigen::Vector3d(0, 0, 0.05), Eigen::Vector3d::UnitY());
    // What the camera really saw: turned about its own vertical axis since calibration.
    Rigid3d seen = image.cam_from_world;
    if (i == turned_view) {
      seen = Rigid3d(Eigen::Quaterniond(
                         Eigen::AngleAxisd(turned_deg * M_PI / 180, Eigen::Vector3d::UnitY())),
                     Eigen::Vector3d::Zero()) *
             seen;
    }
    Landmarks2D points;
    for (int id = 0; id < kNumLandmarks; ++id) {
      points[id] =
          s.model.cameras[1].Project(seen * face.at(id)) + Eigen::Vector2d(noise(rng), noise(rng));
    }
    s.model.images[image.image_id] = image;
    s.detected[image.image_id] = points;
  }
  return s;
}

TEST(CameraCheck, FindsTheCameraTurnedByTwoDegrees) {
  const Scene s = MakeScene(4, 2.0);
  const auto checks = CheckCamerasWithLandmarks(s.model, s.detected, LandmarkCameraCheckOptions());
  ASSERT_EQ(checks.size(), 9u);
  int checked = 0;
  for (const LandmarkCameraCheck& c : checks) {
    if (c.landmarks == 0) continue;
    ++checked;
    std::printf("%s: %d landmarks, median %.1f px (threshold %.1f)%s\n", c.name.c_str(),
                c.landmarks, c.median_px, c.threshold_px, c.moved ? " moved" : "");
    EXPECT_EQ(c.moved, c.name == "view_4.png") << c.name;
  }
  // Views within 60 degrees of the face are judged.
  EXPECT_GE(checked, 5);
  // 2 degrees at f = 1100 px is about 38 px.
  EXPECT_GT(checks[4].median_px, 30);
}

TEST(CameraCheck, StillCamerasPass) {
  for (double deg : {0.0, 0.2}) {
    const Scene s = MakeScene(4, deg);
    for (const auto& c :
         CheckCamerasWithLandmarks(s.model, s.detected, LandmarkCameraCheckOptions())) {
      EXPECT_FALSE(c.moved) << c.name << " at " << deg << " degrees: " << c.median_px << " px";
    }
  }
}

}  // namespace
}  // namespace facemvs
