// The dense stages on the shared head scan (true cameras), measured against the scan: per-view
// depth error, the fused cloud in the face region, COLMAP's own fusion of our maps, and a
// capture with sensor noise, exposure jitter and blur.
#include <gtest/gtest.h>

#include <filesystem>

#include "facemvs/core/dense_io.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/process.h"
#include "facemvs/eval/geometry_metrics.h"
#include "facemvs/mvs/depth_stage.h"
#include "facemvs/mvs/fusion.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

std::string ScanPath() {
  return std::string(FACEMVS_SHARED_DIR) + "/scans/lee_perry_smith/head.obj";
}

fs::path ScanCapture(const std::string& name, const SynthOptions& base) {
  const fs::path dir = fs::temp_directory_path() / name;
  SynthOptions o = base;
  o.out_dir = dir.string();
  o.calibration_views = 0;
  RunSynth(o, LoadMeshSubject(ScanPath()));
  return dir;
}

// Median |depth - true depth| in mm over pixels with both, and the fraction of true pixels
// that have a depth.
std::pair<double, double> DepthError(const fs::path& dir) {
  const SparseModel model = ReadSparseModelText((dir / "dense/sparse").string());
  std::vector<double> errors;
  size_t with_truth = 0;
  for (const auto& [id, image] : model.images) {
    const cv::Mat truth =
        ReadDenseMapFile((dir / "truth/depth_maps" / (image.name + ".geometric.bin")).string());
    const cv::Mat depth = ReadDenseMapFile(
        (dir / "dense/stereo/depth_maps" / (image.name + ".geometric.bin")).string());
    EXPECT_EQ(depth.size(), truth.size());
    if (depth.size() != truth.size()) continue;
    for (int y = 0; y < truth.rows; ++y) {
      for (int x = 0; x < truth.cols; ++x) {
        const float t = truth.at<float>(y, x), d = depth.at<float>(y, x);
        if (t <= 0) continue;
        ++with_truth;
        if (d > 0) errors.push_back(1000 * std::abs(d - t));
      }
    }
  }
  if (errors.empty()) return {1e9, 0};
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  return {errors[errors.size() / 2], static_cast<double>(errors.size()) / with_truth};
}

GeometryMetrics Evaluate(const fs::path& dir, const std::string& cloud) {
  const SparseModel truth_cameras = ReadSparseModelText((dir / "sparse").string());
  return EvaluateGeometry(ReadObjFile((dir / "truth/mesh.obj").string()),
                          ReadPlyFile((dir / cloud).string()), &truth_cameras,
                          GeometryEvalOptions());
}

void Print(const char* what, const GeometryMetrics& g) {
  std::printf("%s: accuracy median %.3f mm mean %.3f mm; completeness median %.3f mm; "
              "precision %.3f recall %.3f F %.3f at 1 mm\n",
              what, g.accuracy_median_mm, g.accuracy_mean_mm, g.completeness_median_mm,
              g.precision, g.recall, g.fscore);
}

TEST(DenseScan, TwentyFourViewsTrueCameras) {
  if (!FileExists(ScanPath())) GTEST_SKIP() << "shared scan not found at " << ScanPath();
  const fs::path dir = ScanCapture("dense_scan", SynthOptions());
  DepthStageOptions d;
  d.workspace = dir.string();
  const DepthStageSummary ds = RunDepthStage(d);
  EXPECT_EQ(ds.views, 24);
  const auto [median_depth, coverage] = DepthError(dir);
  std::printf("depth: %d views in %.1f s, %.0f M evaluations/s; median |error| %.3f mm, "
              "coverage %.2f\n",
              ds.views, ds.seconds, ds.evaluations_per_second / 1e6, median_depth, coverage);
  EXPECT_LE(median_depth, 0.3);

  FusionOptions f;
  f.workspace = dir.string();
  const FusionSummary fs_summary = RunFusion(f);
  const PointVisibility vis = ReadVisibilityFile((dir / "fused.ply.vis").string());
  ASSERT_EQ(static_cast<int64_t>(vis.size()), fs_summary.points);
  for (const auto& views : vis) {
    ASSERT_GE(static_cast<int>(views.size()), f.min_views);
    for (uint32_t v : views) ASSERT_LT(v, 24u);
  }
  const GeometryMetrics ours = Evaluate(dir, "fused.ply");
  Print("facemvs fuse", ours);
  EXPECT_LE(ours.accuracy_median_mm, 0.3);
  EXPECT_LE(ours.accuracy_mean_mm, 0.5);
  EXPECT_GE(ours.recall, 0.9);
  EXPECT_GE(ours.fscore, 0.9);

  // Interop: COLMAP's own fusion reads our dense workspace.
  ASSERT_FALSE(FindOnPath("colmap").empty()) << "colmap is not on PATH; run scripts/setup.sh";
  ProcessOptions p;
  p.log_path = (dir / "colmap_fusion.log").string();
  const int status = RunProcess({"colmap", "stereo_fusion", "--workspace_path",
                                 (dir / "dense").string(), "--workspace_format", "COLMAP",
                                 "--input_type", "geometric", "--output_path",
                                 (dir / "colmap_fused.ply").string()},
                                p);
  ASSERT_EQ(status, 0) << ReadFileToString(p.log_path);
  const GeometryMetrics colmap = Evaluate(dir, "colmap_fused.ply");
  Print("colmap stereo_fusion", colmap);
  EXPECT_LE(colmap.accuracy_median_mm, 2 * ours.accuracy_median_mm);
  EXPECT_GE(colmap.recall, 0.5);
  fs::remove_all(dir);
}

TEST(DenseScan, NoiseExposureJitterAndBlur) {
  if (!FileExists(ScanPath())) GTEST_SKIP() << "shared scan not found at " << ScanPath();
  SynthOptions s;
  s.noise_sigma = 2.0 / 255;
  s.exposure_jitter = 0.1;
  s.blur_sigma = 0.7;
  s.views = 12;  // 15 degrees apart: the photometric robustness, not the view count
  const fs::path dir = ScanCapture("dense_scan_noise", s);
  DepthStageOptions d;
  d.workspace = dir.string();
  RunDepthStage(d);
  FusionOptions f;
  f.workspace = dir.string();
  RunFusion(f);
  const GeometryMetrics g = Evaluate(dir, "fused.ply");
  Print("noise 2/255, exposure +-10 %, blur 0.7 px", g);
  EXPECT_LE(g.accuracy_median_mm, 0.5);
  EXPECT_GE(g.recall, 0.8);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
