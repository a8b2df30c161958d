#include "facemvs/mvs/fusion.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <limits>

#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "test_scenes.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

// The slanted test plane seen from `views` cameras 4 degrees apart, with true depth and normal
// maps, except that past the first three views nothing of the plane left of x = -0.1 has a
// depth: that strip is agreed on by three views whatever their number.
fs::path PlaneWorkspace(const std::string& name, int views) {
  const fs::path dir = fs::temp_directory_path() / name;
  fs::remove_all(dir);
  std::vector<double> angles;
  for (int v = 0; v < views; ++v) angles.push_back(-30 + 4 * v);
  const test::Scene s = test::Render(test::MakeSurface(true), angles);
  WriteSparseModelText(s.model, (dir / "dense/sparse").string());
  for (const char* d : {"images", "stereo/depth_maps", "stereo/normal_maps"}) {
    CreateDirs((dir / "dense" / d).string());
  }
  const Eigen::Vector3d normal = Eigen::Vector3d(0.06, 0, -0.36).normalized();  // to the cameras
  for (const auto& [id, image] : s.model.images) {
    const Camera& camera = s.model.CameraOf(image);
    const Eigen::Matrix3d k_inv = camera.CalibrationMatrix().inverse();
    const Rigid3d world_from_cam = image.cam_from_world.Inverse();
    cv::Mat depth = s.depths.at(id).clone();
    cv::Mat normals(depth.size(), CV_32FC3);
    const Eigen::Vector3d n = image.cam_from_world.rotation * normal;
    for (int y = 0; y < depth.rows; ++y) {
      for (int x = 0; x < depth.cols; ++x) {
        normals.at<cv::Vec3f>(y, x) = cv::Vec3f(n.x(), n.y(), n.z());
        float& d = depth.at<float>(y, x);
        const Eigen::Vector3d p =
            world_from_cam * (d * (k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1)));
        if (id > 3 && p.x() < -0.1) d = 0;
      }
    }
    const fs::path stereo = dir / "dense/stereo";
    WriteImage((dir / "dense/images" / image.name).string(), s.images.at(id));
    WriteDenseMapFile(depth, (stereo / "depth_maps" / (image.name + ".geometric.bin")).string());
    WriteDenseMapFile(normals, (stereo / "normal_maps" / (image.name + ".geometric.bin")).string());
  }
  return dir;
}

// Fused points in the strip (well inside it) and elsewhere.
std::pair<int, int> StripAndRest(const fs::path& dir, double min_view_share) {
  FusionOptions o;
  o.workspace = dir.string();
  o.min_view_share = min_view_share;
  TriangleMesh cloud;
  RunFusion(o, &cloud);
  int strip = 0, rest = 0;
  for (const auto& p : cloud.vertices) {
    if (p.x() < -0.105) ++strip;
    if (p.x() > -0.095) ++rest;
  }
  return {strip, rest};
}

// Sixteen views face the strip and three agree on it: 4 of 16 is the default share, so it
// goes; by the views alone (3) it stays. Of six views, three are as many as the share asks.
TEST(Fusion, PointsNeedAShareOfTheViewsFacingThem) {
  const fs::path many = PlaneWorkspace("facemvs_fusion_share16", 16);
  const auto [strip_by_share, rest_by_share] = StripAndRest(many, FusionOptions().min_view_share);
  const auto [strip_by_count, rest_by_count] = StripAndRest(many, 0);
  std::printf("16 views: strip %d points by the share, %d by the count alone; rest %d, %d\n",
              strip_by_share, strip_by_count, rest_by_share, rest_by_count);
  EXPECT_EQ(strip_by_share, 0);
  EXPECT_GT(strip_by_count, 10000);
  EXPECT_GT(rest_by_share, 50000);
  const fs::path few = PlaneWorkspace("facemvs_fusion_share6", 6);
  const auto [strip_of_six, rest_of_six] = StripAndRest(few, FusionOptions().min_view_share);
  std::printf("6 views: strip %d points, rest %d\n", strip_of_six, rest_of_six);
  EXPECT_GT(strip_of_six, 10000);
  EXPECT_GT(rest_of_six, 50000);
  FusionOptions bad;
  bad.workspace = many.string();
  bad.min_view_share = 1.5;
  EXPECT_THROW(RunFusion(bad), Error);
  if (!HasFailure()) fs::remove_all(many), fs::remove_all(few);
}

// The sphere cap seen from all round (views 160 degrees apart at the ends), with its true
// depth and unit normals facing each camera; a pixel whose normal is within 6 degrees of
// grazing has no depth, as facemvs's own maps have none there.
fs::path SphereWorkspace(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / name;
  fs::remove_all(dir);
  const test::Scene s =
      test::Render(test::MakeSurface(false), {-80, -60, -40, -20, 0, 20, 40, 60, 80});
  WriteSparseModelText(s.model, (dir / "dense/sparse").string());
  for (const char* d : {"images", "stereo/depth_maps", "stereo/normal_maps"}) {
    CreateDirs((dir / "dense" / d).string());
  }
  const Eigen::Vector3d center(0, 0, 0.6);
  for (const auto& [id, image] : s.model.images) {
    const Eigen::Matrix3d k_inv = s.model.CameraOf(image).CalibrationMatrix().inverse();
    const Rigid3d world_from_cam = image.cam_from_world.Inverse();
    cv::Mat depth = s.depths.at(id).clone();
    cv::Mat normals(depth.size(), CV_32FC3, cv::Scalar::all(0));
    for (int y = 0; y < depth.rows; ++y) {
      for (int x = 0; x < depth.cols; ++x) {
        float& d = depth.at<float>(y, x);
        if (!(d > 0)) continue;
        const Eigen::Vector3d pixel_ray = k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1);
        const Eigen::Vector3d ray = pixel_ray.normalized();
        const Eigen::Vector3d p = world_from_cam * (d * pixel_ray);
        const Eigen::Vector3d n = image.cam_from_world.rotation * (p - center).normalized();
        if (-n.dot(ray) < 0.1) {
          d = 0;
          continue;
        }
        normals.at<cv::Vec3f>(y, x) = cv::Vec3f(n.x(), n.y(), n.z());
      }
    }
    const fs::path stereo = dir / "dense/stereo";
    WriteImage((dir / "dense/images" / image.name).string(), s.images.at(id));
    WriteDenseMapFile(depth, (stereo / "depth_maps" / (image.name + ".geometric.bin")).string());
    WriteDenseMapFile(normals, (stereo / "normal_maps" / (image.name + ".geometric.bin")).string());
  }
  return dir;
}

// Skipping the views a surface turns away from is a shortcut, not an approximation: the same
// points, normals, colours and visibility, with a good share of the lookups spared.
TEST(Fusion, SkippingViewsTheSurfaceTurnsFromChangesNothing) {
  const fs::path dir = SphereWorkspace("facemvs_fusion_sphere");
  FusionOptions o;
  o.workspace = dir.string();
  TriangleMesh skipped, full;
  const FusionSummary with = RunFusion(o, &skipped);
  const std::string vis_with = ReadFileToString((dir / "fused.ply.vis").string());
  o.skip_turned_away = false;
  const FusionSummary without = RunFusion(o, &full);
  const std::string vis_without = ReadFileToString((dir / "fused.ply.vis").string());
  std::printf("%ld points; lookups %ld with the shortcut (%ld spared), %ld without\n",
              static_cast<long>(with.points), static_cast<long>(with.lookups),
              static_cast<long>(with.skipped_turned_away), static_cast<long>(without.lookups));
  EXPECT_GT(with.points, 50000);
  EXPECT_GT(with.skipped_turned_away, with.lookups / 20);
  EXPECT_EQ(without.skipped_turned_away, 0);
  EXPECT_GT(without.lookups, with.lookups);
  ASSERT_EQ(skipped.vertices.size(), full.vertices.size());
  for (size_t i = 0; i < full.vertices.size(); ++i) {
    ASSERT_EQ(skipped.vertices[i], full.vertices[i]) << i;
    ASSERT_EQ(skipped.normals[i], full.normals[i]) << i;
    ASSERT_EQ(skipped.colors[i], full.colors[i]) << i;
  }
  EXPECT_EQ(vis_with, vis_without);
  if (!HasFailure()) fs::remove_all(dir);
}

// A depth that is not a positive number is no depth; a normal map of another size is refused
// with a sentence naming it, not read out of bounds.
TEST(Fusion, BadMapsAreNoDepthOrRefused) {
  const fs::path dir = PlaneWorkspace("facemvs_fusion_bad_maps", 6);
  FusionOptions o;
  o.workspace = dir.string();
  TriangleMesh clean;
  RunFusion(o, &clean);
  const fs::path depth_path = dir / "dense/stereo/depth_maps/v1.png.geometric.bin";
  cv::Mat depth = ReadDenseMapFile(depth_path.string());
  for (int x = 0; x < depth.cols; ++x) {  // one row not a number, one negative
    depth.at<float>(10, x) = std::numeric_limits<float>::quiet_NaN();
    depth.at<float>(11, x) = -depth.at<float>(11, x);
  }
  WriteDenseMapFile(depth, depth_path.string());
  TriangleMesh dirty;
  RunFusion(o, &dirty);
  for (const auto& p : dirty.vertices) ASSERT_TRUE(p.allFinite());
  EXPECT_GT(dirty.vertices.size(), clean.vertices.size() * 9 / 10);
  const fs::path normal_path = dir / "dense/stereo/normal_maps/v2.png.geometric.bin";
  WriteDenseMapFile(cv::Mat(10, 10, CV_32FC3, cv::Scalar::all(0)), normal_path.string());
  try {
    RunFusion(o);
    ADD_FAILURE() << "a normal map of the wrong size was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("v2.png.geometric.bin"), std::string::npos) << e.what();
  }
  if (!HasFailure()) fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
