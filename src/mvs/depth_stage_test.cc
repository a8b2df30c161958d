#include "facemvs/mvs/depth_stage.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/eval/geometry_metrics.h"
#include "facemvs/mvs/fusion.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/synth/synth.h"
#include "expect_error.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

fs::path Capture(const std::string& name, int views, double arc) {
  const fs::path dir = fs::temp_directory_path() / name;
  SynthOptions o;
  o.out_dir = dir.string();
  o.views = views;
  o.arc_deg = arc;
  o.width = 400, o.height = 300;
  o.calibration_views = 0;
  RunSynth(o, MakeBuiltinSubject());
  return dir;
}

// The built-in head from true cameras: geometric depth maps against the true ones.
TEST(DepthStage, BuiltinHeadDepthMapsAgainstTruth) {
  const fs::path dir = Capture("depth_builtin", 8, 70);
  DepthStageOptions o;
  o.workspace = dir.string();
  // The maps are compared in the true cameras' frames: exact cameras agree with the photos,
  // so the photometric refinement leaves them (the alignment's corrections are a few
  // hundredths of a degree).
  const DepthStageSummary s = RunDepthStage(o);
  EXPECT_EQ(s.views, 8);
  std::printf("points alone %.3f px: %d of %d views agree\n",
              s.refinement.points_only_residual_px, s.refinement.agreeing, s.refinement.views);
  EXPECT_EQ(s.refinement.agreeing, 8);
  EXPECT_EQ(s.refinement.refined, 0);
  EXPECT_EQ(s.range_source, "camera arrangement");
  std::vector<double> errors;
  double coverage = 0;
  const SparseModel model = ReadSparseModelText((dir / "dense/sparse").string());
  for (const auto& [id, image] : model.images) {
    const cv::Mat truth =
        ReadDenseMapFile((dir / "truth/depth_maps" / (image.name + ".geometric.bin")).string());
    const cv::Mat depth = ReadDenseMapFile(
        (dir / "dense/stereo/depth_maps" / (image.name + ".geometric.bin")).string());
    ASSERT_EQ(depth.size(), truth.size());
    int covered = 0, with_truth = 0;
    for (int y = 0; y < truth.rows; ++y) {
      for (int x = 0; x < truth.cols; ++x) {
        const float t = truth.at<float>(y, x), d = depth.at<float>(y, x);
        if (t <= 0) continue;
        ++with_truth;
        if (d <= 0) continue;
        ++covered;
        errors.push_back(1000 * std::abs(d - t));
      }
    }
    coverage += static_cast<double>(covered) / with_truth / model.images.size();
    EXPECT_TRUE(FileExists((dir / "dense/stereo/normal_maps" / (image.name + ".geometric.bin")).string()));
  }
  std::sort(errors.begin(), errors.end());
  const double median = errors[errors.size() / 2];
  std::printf("built-in head, 8 views 400x300: median |depth error| %.3f mm, 90%% %.3f mm, "
              "coverage %.2f, %.1f M evaluations/s\n",
              median, errors[errors.size() * 9 / 10], coverage, s.evaluations_per_second / 1e6);
  EXPECT_LE(median, 0.3);
  EXPECT_GE(coverage, 0.6);
  const std::string cfg = ReadFileToString((dir / "dense/stereo/patch-match.cfg").string());
  EXPECT_NE(cfg.find("view_000.png\n"), std::string::npos);

  // Fusion of the same maps, measured against the true mesh in the face region.
  FusionOptions f;
  f.workspace = dir.string();
  TriangleMesh cloud;
  const FusionSummary fs_summary = RunFusion(f, &cloud);
  EXPECT_TRUE(cloud.HasNormals() && cloud.HasColors());
  const TriangleMesh written = ReadPlyFile((dir / "fused.ply").string());
  EXPECT_EQ(written.vertices.size(), cloud.vertices.size());
  const GeometryMetrics g = EvaluateGeometry(ReadObjFile((dir / "truth/mesh.obj").string()), cloud,
                                             &model, GeometryEvalOptions());
  std::printf("fused: %ld points; accuracy median %.3f mm, mean %.3f mm; completeness median "
              "%.3f mm; precision %.3f recall %.3f F %.3f at 1 mm\n",
              static_cast<long>(fs_summary.points), g.accuracy_median_mm, g.accuracy_mean_mm,
              g.completeness_median_mm, g.precision, g.recall, g.fscore);
  EXPECT_LE(g.accuracy_median_mm, 0.3);
  EXPECT_LE(g.accuracy_mean_mm, 0.5);
  EXPECT_GE(g.precision, 0.9);
  fs::remove_all(dir);
}

TEST(DepthStage, BadWorkspaces) {
  DepthStageOptions o;
  o.workspace = (fs::temp_directory_path() / "depth_empty").string();
  fs::create_directories(o.workspace);
  ExpectErrorContaining([&] { RunDepthStage(o); }, "no cameras");
  const fs::path dir = Capture("depth_bad", 3, 30);
  // The photos are read a view per core: the first failing view in order is the one named.
  fs::remove(dir / "images/view_001.png");
  fs::remove(dir / "images/view_002.png");
  o.workspace = dir.string();
  ExpectErrorContaining([&] { RunDepthStage(o); }, "view_001.png");
  fs::copy_file(dir / "images/view_000.png", dir / "images/view_002.png");
  cv::Mat small(10, 12, CV_8UC3, cv::Scalar::all(128));
  WriteImage((dir / "images/view_000.png").string(), small);
  ExpectErrorContaining([&] { RunDepthStage(o); }, "view_000.png' is 12x10 but its camera is");
  // No source view within the angle limits: every view is skipped, which is an error.
  const fs::path far = Capture("depth_far", 3, 179);
  o.workspace = far.string();
  o.sweep.max_angle_deg = 45;
  ExpectErrorContaining([&] { RunDepthStage(o); }, "neighbour");
}

TEST(DepthStage, BadOptions) {
  DepthStageOptions o;
  o.workspace = "ws";
  EXPECT_NO_THROW(o.Check());
  o.align_window_radius = 0;
  ExpectErrorContaining([&] { o.Check(); }, "--align-window-radius");
  o.align_window_radius = 10;
  o.patch_match.window_step = 1;  // 21 x 21 samples: more than the kernel holds
  ExpectErrorContaining([&] { o.Check(); }, "--align-window-radius");
  o = DepthStageOptions();
  o.workspace = "ws";
  o.align_max_size = 32;
  ExpectErrorContaining([&] { o.Check(); }, "--align-size");
  o = DepthStageOptions();
  o.workspace = "ws";
  o.patch_match.geometric_far_directions = 3;
  ExpectErrorContaining([&] { o.Check(); }, "--geometric-far-directions");
}

}  // namespace
}  // namespace facemvs
