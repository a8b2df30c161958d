#include <gtest/gtest.h>

#include <sstream>

#include "facemvs/core/error.h"
#include "facemvs/core/sparse_model.h"
#include "expect_error.h"

namespace facemvs {
namespace {

SparseModel MakeModel() {
  SparseModel model;
  Intrinsics k{1234.5678901234567, 1230.25, 400.125, 299.875, -0.1, 0.02, 1e-4, -2e-4};
  Camera c1 = Camera::Create(CameraModel::kOpenCV, 800, 600, k);
  c1.camera_id = 1;
  Camera c2 = Camera::Create(CameraModel::kPinhole, 640, 480, Intrinsics{500, 501, 320, 240});
  c2.camera_id = 2;
  Intrinsics r{700, 700, 320, 240, -0.05};
  Camera c3 = Camera::Create(CameraModel::kSimpleRadial, 640, 480, r);
  c3.camera_id = 3;
  model.cameras = {{1, c1}, {2, c2}, {3, c3}};
  for (int i = 1; i <= 3; ++i) {
    Image image;
    image.image_id = i;
    image.camera_id = i;
    image.name = i == 2 ? "photo with space.png" : "view_00" + std::to_string(i) + ".png";
    image.cam_from_world.rotation =
        Eigen::Quaterniond(Eigen::AngleAxisd(0.1 * i + 1e-9, Eigen::Vector3d(0.2, 1, 0.1).normalized()));
    image.cam_from_world.translation = Eigen::Vector3d(0.1 * i, -0.3, 0.6 + 1e-12 * i);
    if (i == 1) {
      Point2D p;
      p.xy = Eigen::Vector2d(10.25, 20.125);
      p.point3D_id = 7;
      image.points2D.push_back(p);
      p.point3D_id = -1;
      image.points2D.push_back(p);
    }
    model.images[i] = image;
  }
  Point3D p;
  p.point3D_id = 7;
  p.xyz = Eigen::Vector3d(0.1, 0.2, 0.3333333333333333);
  p.color = {{255, 128, 0}};
  p.error = 0.25;
  p.track = {{1, 0}};
  model.points3D[7] = p;
  return model;
}

SparseModel RoundTrip(const SparseModel& model) {
  std::stringstream cameras, images, points;
  WriteCamerasText(model, cameras);
  WriteImagesText(model, images);
  WritePoints3DText(model, points);
  SparseModel back;
  ReadCamerasText(cameras, &back);
  ReadImagesText(images, &back);
  ReadPoints3DText(points, &back);
  return back;
}

TEST(ColmapText, RoundTripIsExact) {
  const SparseModel model = MakeModel();
  const SparseModel back = RoundTrip(model);
  ASSERT_EQ(back.cameras.size(), model.cameras.size());
  for (const auto& [id, c] : model.cameras) {
    EXPECT_EQ(back.cameras.at(id).model, c.model);
    EXPECT_EQ(back.cameras.at(id).width, c.width);
    EXPECT_EQ(back.cameras.at(id).params, c.params);  // bit-exact
  }
  ASSERT_EQ(back.images.size(), model.images.size());
  for (const auto& [id, im] : model.images) {
    const Image& b = back.images.at(id);
    EXPECT_EQ(b.name, im.name);
    EXPECT_EQ(b.cam_from_world.rotation.coeffs(), im.cam_from_world.rotation.coeffs());
    EXPECT_EQ(b.cam_from_world.translation, im.cam_from_world.translation);
    ASSERT_EQ(b.points2D.size(), im.points2D.size());
    for (size_t k = 0; k < im.points2D.size(); ++k) {
      EXPECT_EQ(b.points2D[k].xy, im.points2D[k].xy);
      EXPECT_EQ(b.points2D[k].point3D_id, im.points2D[k].point3D_id);
    }
  }
  const Point3D& p = back.points3D.at(7);
  EXPECT_EQ(p.xyz, model.points3D.at(7).xyz);
  EXPECT_EQ(p.color, model.points3D.at(7).color);
  EXPECT_EQ(p.track.size(), 1u);
}

void ExpectErrorMentions(const std::string& text,
                         void (*reader)(std::istream&, SparseModel*, const std::string&),
                         const std::string& needle) {
  std::istringstream in(text);
  SparseModel model;
  ExpectErrorContaining([&] { reader(in, &model, "test.txt"); }, needle);
}

// A point seen by images 1 and 3 loses image 1's element; one seen only by image 1 goes, and
// so does image 3's reference to it.
TEST(SparseModelEdit, RemoveImagesKeepsTracksConsistent) {
  SparseModel model = MakeModel();
  Point3D shared = model.points3D.at(7);
  shared.point3D_id = 8;
  shared.track = {{1, 1}, {3, 0}};
  model.points3D[8] = shared;
  model.images.at(1).points2D[1].point3D_id = 8;
  Point2D seen;
  seen.xy = Eigen::Vector2d(5, 6);
  seen.point3D_id = 8;
  model.images.at(3).points2D = {seen, seen};
  model.images.at(3).points2D[1].point3D_id = 7;  // a stale reference to a point image 1 holds
  RemoveImages({1}, &model);
  ASSERT_EQ(model.images.size(), 2u);
  EXPECT_EQ(model.images.count(1), 0u);
  EXPECT_EQ(model.points3D.count(7), 0u);
  ASSERT_EQ(model.points3D.count(8), 1u);
  ASSERT_EQ(model.points3D.at(8).track.size(), 1u);
  EXPECT_EQ(model.points3D.at(8).track[0].image_id, 3);
  EXPECT_EQ(model.images.at(3).points2D[0].point3D_id, 8);
  EXPECT_EQ(model.images.at(3).points2D[1].point3D_id, -1);
  model.Check();
}

TEST(ColmapText, MalformedInputNamesTheLine) {
  ExpectErrorMentions("# c\n1 PINHOLE 800 600 500 500 400\n", ReadCamerasText, "line 2");
  ExpectErrorMentions("1 FISHEYE 800 600 500 400 300\n", ReadCamerasText, "line 1");
  ExpectErrorMentions("1 PINHOLE 800 600 500 nan 400 300\n", ReadCamerasText, "line 1");
  ExpectErrorMentions("1 PINHOLE -5 600 500 500 400 300\n", ReadCamerasText, "line 1");
  ExpectErrorMentions("1 1 0 0 0 0 0 0 1 a.png\n", ReadImagesText, "truncated");
  ExpectErrorMentions("1 2 0 0 0 0 0 0 1 a.png\n\n", ReadImagesText, "unit length");
  ExpectErrorMentions("1 1 0 0 0 0 0 0 1 a.png\n1.0 2.0\n", ReadImagesText, "line 2");
  ExpectErrorMentions("1 0 0 0 255 0 300 0.1\n", ReadPoints3DText, "line 1");
}

}  // namespace
}  // namespace facemvs
