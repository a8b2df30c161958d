// A walk-around video through the whole run: keyframes, cameras, dense surface, report.
#include <gtest/gtest.h>

#include <filesystem>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/pipeline/run.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {
namespace fs = std::filesystem;

TEST(VideoRun, AWalkAroundVideoBecomesAMeasuredFace) {
  const fs::path dir = fs::temp_directory_path() / "video_run";
  fs::remove_all(dir);
  // A phone's video: 8 s at 30 fps, 640x360, motion blur, H.264, with a stop of 1 s.
  SynthOptions s;
  s.out_dir = (dir / "capture").string();
  s.width = 640;
  s.height = 360;
  s.hfov_deg = 60;
  s.seed = 11;
  s.MakeRealistic();
  VideoSynthOptions v;
  v.path = (dir / "capture/walk.mp4").string();
  v.seconds = 8;
  v.bitrate_mbps = 1.4;
  v.stops = {{5, 1}};
  ModelSubjectOptions m;
  m.model_path = FACEMVS_MODEL_FILE;
  m.identity_seed = 4;
  RunSynthVideo(s, v, MakeModelSubject(m));

  RunOptions o;
  o.images_dir = v.path;
  o.workspace = (dir / "ws").string();
  o.video_frames = 18;
  o.holdout = 6;
  o.model_path = FACEMVS_MODEL_FILE;
  o.reference_mesh = (dir / "capture/truth/mesh.obj").string();
  o.reference_cameras = (dir / "capture/sparse").string();
  const RunSummary r = RunPipeline(o);
  EXPECT_EQ(StatusOfStage(r, "frames").rfind("ran: 18 keyframes of 240 frames", 0), 0u)
      << StatusOfStage(r, "frames");
  // Every keyframe registered, on one camera (a video has one lens).
  const SparseModel all = ReadSparseModelText((dir / "ws/eval/cameras_all").string());
  EXPECT_EQ(all.images.size(), 18u);
  EXPECT_EQ(all.cameras.size(), 1u);
  const double accuracy = r.report["geometry"]["accuracy_median_mm"].get<double>();
  const double psnr = r.report["images"]["psnr_mean"].get<double>();
  std::printf(
      "video 640x360, 18 keyframes: accuracy median %.3f mm, recall %.3f, held-out PSNR "
      "%.2f dB (%.1f %% covered)\n",
      accuracy, r.report["geometry"]["recall_1mm"].get<double>(), psnr,
      100 * r.report["images"]["coverage_mean"].get<double>());
  // A face about 150 px wide: measured 1.0 mm at 20 keyframes of 640x360 (the 1080p video of
  // the issue reaches its 0.3 mm floor; see the closing note).
  EXPECT_LE(accuracy, 1.5);
  EXPECT_GE(psnr, 18.0);
  // The report shows the frames kept and why.
  const std::string html = ReadFileToString((dir / "ws/eval/report.html").string());
  EXPECT_NE(html.find("Frames from the video"), std::string::npos);
  EXPECT_NE(html.find("frame_"), std::string::npos);
  // A rerun finds the keyframes up to date.
  RunOptions again = o;
  again.to_stage = "cameras";
  const RunSummary second = RunPipeline(again);
  EXPECT_EQ(StatusOfStage(second, "frames"), "up to date");
  EXPECT_EQ(StatusOfStage(second, "cameras"), "up to date");
}

TEST(VideoRun, InputThatIsNeitherPhotosNorVideoIsOneSentence) {
  const fs::path dir = fs::temp_directory_path() / "video_run_bad";
  fs::create_directories(dir);
  const fs::path text = dir / "notes.txt";
  WriteFileAtomic(text.string(), "hello\n");
  RunOptions o;
  o.images_dir = text.string();
  o.workspace = (dir / "ws").string();
  try {
    RunPipeline(o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("neither a folder of photos nor a video"),
              std::string::npos)
        << e.what();
  }
  const fs::path broken = dir / "broken.mp4";
  WriteFileAtomic(broken.string(), std::string(5000, 'x'));
  o.images_dir = broken.string();
  try {
    RunPipeline(o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("cannot be decoded"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace facemvs
