// The fit stage on whole captures: landmarks and fused points from the photos of the shared
// scan, and of a model subject whose cameras were scaled by an unknown factor.
#include <gtest/gtest.h>

#include <filesystem>

#include "facemvs/core/file_util.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/eval/geometry_metrics.h"
#include "facemvs/face/face_stage.h"
#include "facemvs/morph/fit_stage.h"
#include "facemvs/mvs/depth_stage.h"
#include "facemvs/mvs/fusion.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

std::string Shared(const std::string& path) { return std::string(FACEMVS_SHARED_DIR) + "/" + path; }

// landmarks, depth and fuse on a capture with its (true) cameras.
void Reconstruct(const fs::path& dir) {
  LandmarksStageOptions l;
  l.workspace = dir.string();
  RunLandmarksStage(l);
  DepthStageOptions d;
  d.workspace = dir.string();
  RunDepthStage(d);
  FusionOptions f;
  f.workspace = dir.string();
  RunFusion(f);
}

// The fitted face region (the part of the model the data was matched to) in the world.
TriangleMesh FittedRegion(const fs::path& dir, const std::string& model_path) {
  const MorphableModel model = LoadMorphableModel(model_path);
  TriangleMesh mesh = ReadObjFile((dir / "fit/face_3dmm.obj").string());
  std::vector<Eigen::Vector3i> faces;
  for (const auto& t : mesh.faces) {
    if (model.InRegion("face_narrow", t[0]) && model.InRegion("face_narrow", t[1]) &&
        model.InRegion("face_narrow", t[2])) {
      faces.push_back(t);
    }
  }
  mesh.faces = faces;
  mesh.face_texcoords.clear();
  return mesh;
}

TEST(FitCapture, SharedScan) {
  const std::string scan = Shared("scans/lee_perry_smith/head.obj");
  const std::string model = std::string(FACEMVS_MODEL_FILE);
  if (!FileExists(scan)) GTEST_SKIP() << "shared scan not found at " << scan;
  const fs::path dir = fs::temp_directory_path() / "fit_scan";
  SynthOptions s;
  s.out_dir = dir.string();
  s.calibration_views = 0;
  RunSynth(s, LoadMeshSubject(scan));
  Reconstruct(dir);
  FitStageOptions o;
  o.workspace = dir.string();
  o.model_path = model;
  const FitStageSummary summary = RunFitStage(o);

  const SparseModel cameras = ReadSparseModelText((dir / "sparse").string());
  const TriangleMesh truth = ReadObjFile((dir / "truth/mesh.obj").string());
  GeometryEvalOptions e;
  const GeometryMetrics fitted = EvaluateGeometry(truth, FittedRegion(dir, model), &cameras, e);
  const GeometryMetrics fused =
      EvaluateGeometry(truth, ReadPlyFile((dir / "fused.ply").string()), &cameras, e);
  const GeometryMetrics regularized =
      EvaluateGeometry(truth, ReadPlyFile((dir / "fused_regularized.ply").string()), &cameras, e);
  std::printf("scan: fit in %.2f s, scale %.4f +- %.4f; fitted face to the scan: mean %.3f mm, "
              "median %.3f mm\n",
              summary.fit.seconds, summary.fit.world_from_model.scale, summary.fit.scale_stddev,
              fitted.accuracy_mean_mm, fitted.accuracy_median_mm);
  std::printf("fused: accuracy median %.3f mean %.3f mm, recall %.4f; regularized (%ld dropped, "
              "%ld added): accuracy median %.3f mean %.3f mm, recall %.4f\n",
              fused.accuracy_median_mm, fused.accuracy_mean_mm, fused.recall,
              long(summary.regularize.dropped), long(summary.regularize.added),
              regularized.accuracy_median_mm, regularized.accuracy_mean_mm, regularized.recall);
  EXPECT_LE(fitted.accuracy_mean_mm, 2.0);
  // Prior points are less accurate than the photos' (about 0.3 mm against 0.05 mm), so they
  // are added only in holes whose rim the model fits within 0.2 mm.
  EXPECT_LE(regularized.accuracy_median_mm, fused.accuracy_median_mm + 0.002);
  EXPECT_LE(regularized.accuracy_mean_mm, fused.accuracy_mean_mm * 1.03);
  // PatchMatch leaves few holes on this capture (recall 0.997); the prior fills some of what
  // is left and never loses any (holes cut on purpose: morph/fit).
  EXPECT_GT(summary.regularize.added, 0);
  EXPECT_GE(regularized.recall, fused.recall + 0.1 * (1 - fused.recall));
  fs::remove_all(dir);
}

TEST(FitCapture, ModelSubjectWithScaledCameras) {
  const std::string model = std::string(FACEMVS_MODEL_FILE);
  ASSERT_TRUE(FileExists(model)) << "the shipped model is missing: " << model;
  const fs::path dir = fs::temp_directory_path() / "fit_scaled";
  ModelSubjectOptions mo;
  mo.model_path = model;
  mo.identity_seed = 3;
  SynthOptions s;
  s.out_dir = dir.string();
  s.calibration_views = 0;
  RunSynth(s, MakeModelSubject(mo));
  // The cameras as structure from motion would give them: metres times an unknown factor.
  const double factor = 0.37;
  const SparseModel truth = ReadSparseModelText((dir / "sparse").string());
  ScaleWorkspace(dir.string(), factor);
  Reconstruct(dir);
  FitStageOptions o;
  o.workspace = dir.string();
  o.model_path = model;
  o.scale_from = "model";
  const FitStageSummary summary = RunFitStage(o);
  const double recovered = 1 / summary.applied_scale;
  std::printf("scaled cameras: factor %.4f, recovered %.4f +- %.4f (%.2f %%)\n", factor, recovered,
              summary.fit.scale_stddev, 100 * (recovered / factor - 1));
  // Within 1 % with the plane sweep's depth; PatchMatch's reaches the face's rim, where the
  // fit finds correspondences less well (-1.4 % without view alignment, -1.6 % with it).
  EXPECT_NEAR(recovered / factor, 1.0, 0.02);
  // The workspace is metric again: its cameras match the true ones.
  const SparseModel scaled = ReadSparseModelText((dir / "sparse").string());
  for (const auto& [id, image] : truth.images) {
    EXPECT_LE((scaled.images.at(id).ProjectionCenter() - image.ProjectionCenter()).norm(), 0.015);
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
