// Rig mode: fixed cameras from an earlier capture's workspace serve a new subject; a camera
// turned by 2 degrees since, or a photo the rig has no camera for, stops the run by name.
#include <gtest/gtest.h>

#include <filesystem>

#include "expect_error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/pipeline/batch.h"
#include "facemvs/pipeline/run.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

SynthOptions Capture(const fs::path& out, uint32_t seed) {
  SynthOptions s;
  s.out_dir = out.string();
  s.views = 12;
  s.width = 800, s.height = 600;
  s.calibration_views = 0;
  s.seed = seed;
  return s;
}

SynthSubject Subject(uint32_t identity, const char* expression, float weight) {
  ModelSubjectOptions m;
  m.model_path = FACEMVS_MODEL_FILE;
  m.identity_seed = identity;
  if (expression) m.expressions = {{expression, weight}};
  return MakeModelSubject(m);
}

TEST(Rig, CamerasFromAWorkspaceThenAMovedCamera) {
  const fs::path dir = fs::temp_directory_path() / "rig";
  fs::remove_all(dir);
  // The calibration capture: its cameras recovered once (here imported: true cameras).
  RunSynth(Capture(dir / "calibration", 3), Subject(1, nullptr, 0));
  RunOptions cal;
  cal.images_dir = (dir / "calibration/images").string();
  cal.workspace = (dir / "rig").string();
  cal.cameras_from = "import";
  cal.import_path = (dir / "calibration/sparse").string();
  cal.holdout = 6;
  cal.model_path = FACEMVS_MODEL_FILE;
  cal.to_stage = "cameras";
  RunPipeline(cal);

  // A new subject in the same rig, another expression.
  SynthOptions next = Capture(dir / "captures/subject2", 9);
  next.rig_cameras = (dir / "calibration/sparse").string();
  RunSynth(next, Subject(2, "jawOpen", 0.3f));
  BatchOptions b;
  b.captures_dir = (dir / "captures").string();
  b.out_dir = (dir / "out").string();
  b.run.cameras_from = (dir / "rig").string();
  b.run.holdout = 6;
  b.run.model_path = FACEMVS_MODEL_FILE;
  const std::vector<BatchEntry> entries = RunBatch(b);
  ASSERT_EQ(entries.size(), 1u);
  const BatchEntry& e = entries[0];
  ASSERT_EQ(e.status, "ok") << e.error;
  std::printf(
      "rig capture: accuracy median %.3f mm, held-out PSNR %.2f dB (%.1f %% covered), "
      "%.0f s\n",
      e.accuracy_median_mm, e.psnr, 100 * e.coverage, e.seconds);
  EXPECT_EQ(e.views_registered, 12);  // every camera of the rig, held-out ones too
  EXPECT_LE(e.accuracy_median_mm, 0.3);
  EXPECT_GE(e.coverage, 0.9);
  const std::string run_state = ReadFileToString((dir / "out/subject2/run_state.json").string());
  EXPECT_NE(run_state.find("rig"), std::string::npos);
  // No structure from motion: the cameras are the rig's, unchanged.
  const SparseModel rig = ReadSparseModelText((dir / "rig/eval/cameras_all").string());
  const SparseModel used = ReadSparseModelText((dir / "out/subject2/eval/cameras_all").string());
  ASSERT_EQ(used.images.size(), rig.images.size());
  for (const auto& [id, image] : used.images) {
    EXPECT_LT(
        (image.cam_from_world.translation - rig.images.at(id).cam_from_world.translation).norm(),
        1e-9);
  }

  // The same subject seen after view_005's camera turned 2 degrees about its vertical axis.
  SparseModel turned = ReadSparseModelText((dir / "calibration/sparse").string());
  for (auto& [id, image] : turned.images) {
    if (image.name != "view_005.png") continue;
    image.cam_from_world =
        Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(2 * M_PI / 180, Eigen::Vector3d::UnitY())),
                Eigen::Vector3d::Zero()) *
        image.cam_from_world;
  }
  fs::create_directories(dir / "turned_rig");
  WriteSparseModelText(turned, (dir / "turned_rig").string());
  SynthOptions moved = Capture(dir / "moved", 9);
  moved.rig_cameras = (dir / "turned_rig").string();
  RunSynth(moved, Subject(2, "jawOpen", 0.3f));
  RunOptions o;
  o.images_dir = (dir / "moved/images").string();
  o.workspace = (dir / "moved_ws").string();
  o.cameras_from = (dir / "rig").string();
  o.model_path = FACEMVS_MODEL_FILE;
  ExpectErrorContaining([&] { RunPipeline(o); }, "view_005.png has moved");

  // A photo the rig has no camera for.
  fs::copy_file(dir / "moved/images/view_001.png", dir / "moved/images/extra.png");
  o.workspace = (dir / "extra_ws").string();
  ExpectErrorContaining([&] { RunPipeline(o); }, "extra.png");
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
