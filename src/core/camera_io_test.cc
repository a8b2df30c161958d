// COLMAP binary and transforms.json round trips, the OpenGL axis convention, and intrinsics
// of crops and resizes.
#include <gtest/gtest.h>

#include <sstream>

#include "facemvs/core/camera_json.h"
#include "facemvs/core/error.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/core/transforms_io.h"
#include "expect_error.h"

namespace facemvs {
namespace {

SparseModel MakeModel(bool distorted) {
  SparseModel model;
  Intrinsics k{1100.25, 1099.5, 401.5, 298.25};
  if (distorted) k.k1 = -0.1, k.k2 = 0.02, k.p1 = 1e-4, k.p2 = -2e-4;
  Camera c = Camera::Create(distorted ? CameraModel::kOpenCV : CameraModel::kPinhole, 800, 600, k);
  c.camera_id = 1;
  model.cameras[1] = c;
  for (int i = 1; i <= 5; ++i) {
    Image image;
    image.image_id = i;
    image.camera_id = 1;
    image.name = "view_" + std::to_string(i) + ".png";
    const double a = 0.3 * i;
    image.cam_from_world =
        LookAt(Eigen::Vector3d(0.6 * std::sin(a), 0.05 * i, 0.6 * std::cos(a)),
               Eigen::Vector3d(0, 0.01, 0), Eigen::Vector3d::UnitY());
    Point2D p;
    p.xy = Eigen::Vector2d(10.5 * i, 20.25);
    p.point3D_id = i == 1 ? 3 : -1;
    image.points2D.push_back(p);
    model.images[i] = image;
  }
  Point3D p;
  p.point3D_id = 3;
  p.xyz = Eigen::Vector3d(0.01, 0.02, 0.03);
  p.color = {{1, 2, 3}};
  p.error = 0.5;
  p.track = {{1, 0}};
  model.points3D[3] = p;
  return model;
}

TEST(ColmapBinary, RoundTripIsExact) {
  const SparseModel model = MakeModel(true);
  std::stringstream cameras, images, points;
  WriteCamerasBinary(model, cameras);
  WriteImagesBinary(model, images);
  WritePoints3DBinary(model, points);
  SparseModel back;
  ReadCamerasBinary(cameras, &back, "cameras.bin");
  ReadImagesBinary(images, &back, "images.bin");
  ReadPoints3DBinary(points, &back, "points3D.bin");
  EXPECT_EQ(back.cameras.at(1).params, model.cameras.at(1).params);
  for (const auto& [id, im] : model.images) {
    EXPECT_EQ(back.images.at(id).name, im.name);
    EXPECT_EQ(back.images.at(id).cam_from_world.translation, im.cam_from_world.translation);
    EXPECT_EQ(back.images.at(id).points2D[0].point3D_id, im.points2D[0].point3D_id);
  }
  EXPECT_EQ(back.points3D.at(3).xyz, model.points3D.at(3).xyz);
}

TEST(ColmapBinary, TruncatedOrHugeCountsAreErrors) {
  std::stringstream images;
  WriteImagesBinary(MakeModel(false), images);
  std::string bytes = images.str();
  std::istringstream truncated(bytes.substr(0, bytes.size() - 5));
  SparseModel m;
  EXPECT_THROW(ReadImagesBinary(truncated, &m, "images.bin"), Error);
  std::string huge(8, '\xff');
  std::istringstream bomb(huge);
  EXPECT_THROW(ReadCamerasBinary(bomb, &m, "cameras.bin"), Error);
}

TEST(Transforms, RoundTripKeepsCamerasAndFrameOrder) {
  for (bool distorted : {false, true}) {
    const SparseModel model = MakeModel(distorted);
    const nlohmann::json t = ModelToTransforms(model);
    ASSERT_EQ(t["frames"].size(), 5u);
    EXPECT_EQ(t["frames"][2]["file_path"], "images/view_3.png");
    EXPECT_EQ(t["camera_model"], distorted ? "OPENCV" : "PINHOLE");
    const SparseModel back = TransformsToModel(t, "t.json");
    ASSERT_EQ(back.images.size(), 5u);
    const Camera& c = back.cameras.at(1);
    for (size_t i = 0; i < c.params.size(); ++i) {
      EXPECT_NEAR(c.params[i], model.cameras.at(1).params[i], 1e-12);
    }
    for (const auto& [id, im] : model.images) {
      const Image& b = back.images.at(id);
      EXPECT_EQ(b.name, im.name);
      EXPECT_LT(b.cam_from_world.rotation.angularDistance(im.cam_from_world.rotation), 1e-9);
      EXPECT_LT((b.cam_from_world.translation - im.cam_from_world.translation).norm(), 1e-9);
    }
  }
}

// A camera at z = +1 with the identity OpenGL rotation looks down -z with y up: world +x is
// image right, world +y is image up, the origin is at the principal point.
TEST(Transforms, OpenGLAxesProjectKnownPoints) {
  const nlohmann::json t = {
      {"camera_model", "PINHOLE"}, {"fl_x", 500}, {"fl_y", 500}, {"cx", 320}, {"cy", 240},
      {"w", 640}, {"h", 480},
      {"frames",
       {{{"file_path", "images/a.png"},
         {"transform_matrix", {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 1}, {0, 0, 0, 1}}}}}}};
  const SparseModel m = TransformsToModel(t, "t.json");
  const Image& image = m.images.at(1);
  const Camera& camera = m.CameraOf(image);
  const auto project = [&](double x, double y, double z) {
    const Eigen::Vector3d pc = image.cam_from_world * Eigen::Vector3d(x, y, z);
    EXPECT_GT(pc.z(), 0);
    return camera.Project(pc);
  };
  EXPECT_LT((project(0, 0, 0) - Eigen::Vector2d(320, 240)).norm(), 1e-9);
  EXPECT_LT((project(0.1, 0, 0) - Eigen::Vector2d(370, 240)).norm(), 1e-9);
  EXPECT_LT((project(0, 0.1, 0) - Eigen::Vector2d(320, 190)).norm(), 1e-9);
  EXPECT_EQ(image.name, "a.png");
}

TEST(Transforms, MissingKeysAndBadMatricesAreErrors) {
  const auto expect_error = [](const nlohmann::json& t, const std::string& needle) {
    ExpectErrorContaining([&] { TransformsToModel(t, "t.json"); }, needle);
  };
  const nlohmann::json frame = {{"file_path", "a.png"},
                                {"transform_matrix", {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 1}, {0, 0, 0, 1}}}};
  expect_error({{"fl_x", 500}}, "frames");
  expect_error({{"fl_y", 500}, {"cx", 1}, {"cy", 1}, {"w", 4}, {"h", 4}, {"frames", {frame}}}, "fl_x");
  expect_error({{"fl_x", 500}, {"fl_y", 500}, {"cx", 1}, {"cy", 1}, {"w", 4}, {"frames", {frame}}}, "'h'");
  nlohmann::json scaled = frame;
  scaled["transform_matrix"][0][0] = 2;
  expect_error({{"fl_x", 500}, {"fl_y", 500}, {"cx", 1}, {"cy", 1}, {"w", 4}, {"h", 4},
                {"frames", {scaled}}},
               "rotation");
  nlohmann::json no_matrix = frame;
  no_matrix.erase("transform_matrix");
  expect_error({{"fl_x", 500}, {"fl_y", 500}, {"cx", 1}, {"cy", 1}, {"w", 4}, {"h", 4},
                {"frames", {no_matrix}}},
               "transform_matrix");
  // Wrong JSON types (found by fuzzing: a number as camera_model aborted the reader).
  expect_error({{"camera_model", 742254792},
                {"fl_x", 500},
                {"fl_y", 500},
                {"cx", 1},
                {"cy", 1},
                {"w", 4},
                {"h", 4},
                {"frames", {frame}}},
               "'camera_model' is not a string");
  expect_error(
      {{"fl_x", 500}, {"fl_y", 500}, {"cx", 1}, {"cy", 1}, {"w", 4}, {"h", 4}, {"frames", {42}}},
      "is not a JSON object");
}

// Crops move the principal point by the offset and resizes scale continuous coordinates:
// a 3D point lands on the same image content, within 0.01 px.
TEST(CropResize, ProjectionsFollowTheImageContent) {
  const SparseModel model = MakeModel(true);
  const Camera& camera = model.cameras.at(1);
  const Image& image = model.images.at(2);
  const Camera cropped = CropCamera(camera, 120, 80, 500, 400);
  const Camera resized = ResizeCamera(cropped, 250, 200);
  const Camera wrong = [&] {  // the common mistake: principal point at the crop's centre
    Intrinsics k = cropped.GetIntrinsics();
    k.cx = 250, k.cy = 200;
    return Camera::Create(cropped.model, 500, 400, k);
  }();
  double worst = 0, worst_wrong = 0;
  for (int i = 0; i < 50; ++i) {
    const Eigen::Vector3d p(0.02 * std::sin(i), 0.015 * std::cos(3 * i), 0.01 * (i % 7) - 0.03);
    const Eigen::Vector3d pc = image.cam_from_world * p;
    const Eigen::Vector2d full = camera.Project(pc);
    // Pixel (x, y) of the full image is pixel (x - 120, y - 80) of the crop; resizing by 1/2
    // maps continuous coordinates u to u / 2 (pixel edges to edges).
    const Eigen::Vector2d expected = (full - Eigen::Vector2d(120, 80)) / 2;
    worst = std::max(worst, (resized.Project(pc) - expected).norm());
    worst_wrong = std::max(worst_wrong, (wrong.Project(pc) - (full - Eigen::Vector2d(120, 80))).norm());
  }
  EXPECT_LT(worst, 0.01);
  EXPECT_GT(worst_wrong, 10);
  EXPECT_THROW(CropCamera(camera, 700, 0, 200, 100), Error);
}

// The longer side to at most max_size, rounded as sfm rounds its photos; nothing otherwise.
TEST(CameraIo, ShrinkCamera) {
  Intrinsics k;
  k.fx = k.fy = 1854.5, k.cx = 1372.8, k.cy = 772.7, k.k1 = -0.05;
  const Camera full = Camera::Create(CameraModel::kOpenCV, 2736, 1540, k);
  const Camera small = ShrinkCamera(full, 800);
  EXPECT_EQ(small.width, 800);
  EXPECT_EQ(small.height, 450);  // 1540 * 800 / 2736 = 450.3
  EXPECT_NEAR(small.GetIntrinsics().fx, 1854.5 * 800 / 2736, 1e-9);
  EXPECT_NEAR(small.GetIntrinsics().cy, 772.7 * 450 / 1540, 1e-9);
  EXPECT_EQ(small.GetIntrinsics().k1, -0.05);
  EXPECT_EQ(ShrinkCamera(full, 2736).params, full.params);
  EXPECT_EQ(ShrinkCamera(full, 0).width, 2736);
}

}  // namespace
}  // namespace facemvs
