#include "facemvs/sfm/triangulate.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "facemvs/core/error.h"
#include "facemvs/synth/synth.h"
#include "expect_error.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

fs::path Capture(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / name;
  SynthOptions o;
  o.out_dir = dir.string();
  o.views = 12;
  o.arc_deg = 120;
  o.width = 640, o.height = 480;
  o.calibration_views = 0;
  o.background = SynthBackground::kClutter;  // a still room: features everywhere
  RunSynth(o, MakeBuiltinSubject());
  return dir;
}

// Points from the true cameras lie on the true surface; a sub-model in another frame (two
// cameras turned and moved together, as a reference model's second component can be) is
// named and left out of the points.
TEST(KnownPoseTriangulation, PointsOnTheSurfaceAndAMisplacedGroupNamed) {
  const fs::path dir = Capture("triangulate");
  SparseModel model = ReadSparseModelText((dir / "sparse").string());
  SparseModel truth = model;
  KnownPoseTriangulationOptions o;
  const KnownPoseTriangulationSummary s =
      TriangulateKnownPoses((dir / "images").string(), o, &model);
  EXPECT_TRUE(s.inconsistent.empty());
  ASSERT_GT(s.points, 500);
  // Reprojection into every observing view.
  std::vector<double> errors;
  for (const auto& [pid, p] : model.points3D) {
    for (const auto& t : p.track) {
      const Image& image = model.images.at(t.image_id);
      const Eigen::Vector2d uv = model.CameraOf(image).Project(image.cam_from_world * p.xyz);
      errors.push_back((uv - image.points2D[t.point2D_idx].xy).norm());
    }
  }
  std::sort(errors.begin(), errors.end());
  std::printf("%ld points from %d pairs, reprojection median %.2f px, 95%% %.2f px\n",
              static_cast<long>(s.points), s.pairs, errors[errors.size() / 2],
              errors[errors.size() * 95 / 100]);
  EXPECT_LE(errors[errors.size() / 2], 0.7);

  // Views 3 and 4 moved together into another frame.
  const Rigid3d other(Eigen::Quaterniond(Eigen::AngleAxisd(0.8, Eigen::Vector3d(0.3, 1, 0.2).normalized())),
                      Eigen::Vector3d(0.2, -0.1, 0.3));
  for (int id : {4, 5}) truth.images.at(id).cam_from_world = truth.images.at(id).cam_from_world * other;
  const KnownPoseTriangulationSummary bad =
      TriangulateKnownPoses((dir / "images").string(), o, &truth);
  std::printf("misplaced: %zu views named\n", bad.inconsistent.size());
  ASSERT_EQ(bad.inconsistent.size(), 2u);
  EXPECT_EQ(bad.inconsistent[0], truth.images.at(4).name);
  EXPECT_EQ(bad.inconsistent[1], truth.images.at(5).name);
  for (const auto& [pid, p] : truth.points3D) {
    for (const auto& t : p.track) EXPECT_TRUE(t.image_id != 4 && t.image_id != 5);
  }
  fs::remove_all(dir);
}

TEST(KnownPoseTriangulation, BadInput) {
  SparseModel model;
  ExpectErrorContaining(
      [&] { TriangulateKnownPoses("/nonexistent", KnownPoseTriangulationOptions(), &model); },
      "at least two");
  KnownPoseTriangulationOptions o;
  o.ratio = 2;
  EXPECT_THROW(o.Check(), Error);
}

}  // namespace
}  // namespace facemvs
