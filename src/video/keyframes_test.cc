#include "facemvs/video/keyframes.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <numeric>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {
namespace fs = std::filesystem;

fs::path Scratch() {
  const fs::path dir = fs::temp_directory_path() / "keyframes_test";
  fs::create_directories(dir);
  return dir;
}

struct TestVideo {
  std::string video;
  nlohmann::json frames;  // the truth per frame
};

// A 3DMM identity filmed walking 180 degrees around it with a phone's defects (640x360).
TestVideo MakeVideo(const std::string& name, double seconds, std::vector<TimeSpan> shaken,
                    std::vector<TimeSpan> stops) {
  const fs::path dir = Scratch() / name;
  SynthOptions o;
  o.out_dir = (dir / "truth").string();
  o.width = 640;
  o.height = 360;
  o.hfov_deg = 60;
  o.seed = 3;
  o.MakeRealistic();
  VideoSynthOptions v;
  v.path = (dir / "walk.mp4").string();
  v.seconds = seconds;
  v.fps = 24;
  v.bitrate_mbps = 1.4;  // a phone's 12 Mbit/s at 1080p, per pixel
  v.shaken = shaken;
  v.stops = stops;
  ModelSubjectOptions m;
  m.model_path = FACEMVS_MODEL_FILE;
  m.identity_seed = 2;
  m.subdivisions = 1;
  RunSynthVideo(o, v, MakeModelSubject(m));
  TestVideo t;
  t.video = v.path;
  t.frames =
      nlohmann::json::parse(ReadFileToString((dir / "truth/truth/truth.json").string()))["frames"];
  return t;
}

std::vector<double> ChosenAzimuths(const KeyframeSelection& sel, const nlohmann::json& truth) {
  std::vector<double> az;
  for (int i : sel.chosen) az.push_back(truth[sel.frames[i].index]["azimuth_deg"].get<double>());
  std::sort(az.begin(), az.end());
  return az;
}

void PrintKeyframes(const KeyframeSelection& sel, const nlohmann::json& truth) {
  for (int i : sel.chosen) {
    const FrameRecord& f = sel.frames[i];
    std::printf("  keyframe %3lld  t %.2f s  azimuth %7.2f  viewpoint %7.2f  sharp %.2fx  %s%s\n",
                static_cast<long long>(f.index), f.time_s,
                truth[f.index]["azimuth_deg"].get<double>(), f.viewpoint,
                f.sharpness / f.window_median,
                truth[f.index]["shaken"].get<bool>() ? "shaken " : "",
                truth[f.index]["stopped"].get<bool>() ? "stopped" : "");
  }
}

TEST(Keyframes, SpreadOverTheWalkAndSharp) {
  const TestVideo t = MakeVideo("clean", 6, {}, {});
  const FaceYaw yaw(FACEMVS_MODEL_FILE);
  KeyframeOptions o;
  o.frames = 12;
  const KeyframeSelection sel = SelectKeyframes(t.video, o, &yaw);
  ASSERT_EQ(sel.frames.size(), 144u);
  EXPECT_EQ(sel.viewpoint_units, "degrees");
  EXPECT_GT(sel.faces_found, 5);
  ASSERT_EQ(sel.chosen.size(), 12u);
  PrintKeyframes(sel, t.frames);
  for (int i : sel.chosen) {
    EXPECT_GT(sel.frames[i].sharpness, sel.frames[i].neighbourhood_median)
        << "frame " << sel.frames[i].index;
  }
  const std::vector<double> az = ChosenAzimuths(sel, t.frames);
  const double mean = (az.back() - az.front()) / (az.size() - 1);
  double worst = 0;
  for (size_t k = 1; k < az.size(); ++k) worst = std::max(worst, az[k] - az[k - 1]);
  std::printf(
      "clean walk: keyframes from %.1f to %.1f deg, mean spacing %.2f, largest gap %.2f (%.2fx)\n",
      az.front(), az.back(), mean, worst, worst / mean);
  // The selection keeps each keyframe within a quarter of the spacing of its target in the
  // estimated viewpoint (1.5x at most); the estimate may be 25 % off over one gap.
  EXPECT_LE(worst, 1.5 * 1.25 * mean);
  std::vector<int> chosen = sel.chosen;
  std::sort(chosen.begin(), chosen.end());
  double worst_rate = 1;
  for (size_t k = 1; k < chosen.size(); ++k) {
    const FrameRecord &a = sel.frames[chosen[k - 1]], &b = sel.frames[chosen[k]];
    const double truth = t.frames[b.index]["azimuth_deg"].get<double>() -
                         t.frames[a.index]["azimuth_deg"].get<double>();
    const double r = truth / (b.viewpoint - a.viewpoint);
    if (std::abs(std::log(r)) > std::abs(std::log(worst_rate))) worst_rate = r;
  }
  std::printf("clean walk: the viewpoint's worst gap is %.2fx the truth's\n", 1 / worst_rate);
  // A yaw read short at the end of the faces' run once bent the estimate 38 % over a gap.
  EXPECT_LT(std::abs(std::log(worst_rate)), std::log(1.25));
  EXPECT_LT(az.front(), -90 + 1.5 * mean);
  EXPECT_GT(az.back(), 90 - 1.5 * mean);
}

TEST(Keyframes, NoneFromTheBlurNoDuplicatesFromTheStop) {
  const TestVideo t = MakeVideo("hard", 8, {{2.5, 2}}, {{5.5, 1}});
  const FaceYaw yaw(FACEMVS_MODEL_FILE);
  KeyframeOptions o;
  o.frames = 12;
  const KeyframeSelection sel = SelectKeyframes(t.video, o, &yaw);
  int shaken_blurred = 0, shaken = 0;
  for (const FrameRecord& f : sel.frames) {
    if (t.frames[f.index]["shaken"].get<bool>()) ++shaken, shaken_blurred += f.blurred;
  }
  std::printf("shaken stretch: %d of %d frames found blurred\n", shaken_blurred, shaken);
  PrintKeyframes(sel, t.frames);
  for (int i : sel.chosen) {
    EXPECT_FALSE(t.frames[sel.frames[i].index]["shaken"].get<bool>())
        << "keyframe " << sel.frames[i].index << " is from the shaken stretch";
  }
  int stopped = 0;
  for (int i : sel.chosen) stopped += t.frames[sel.frames[i].index]["stopped"].get<bool>();
  EXPECT_LE(stopped, 1) << "keyframes from the stop";
  const std::vector<double> az = ChosenAzimuths(sel, t.frames);
  const double mean = (az.back() - az.front()) / (az.size() - 1);
  double closest = 1e9;
  for (size_t k = 1; k < az.size(); ++k) closest = std::min(closest, az[k] - az[k - 1]);
  std::printf("hard walk: %zu keyframes, closest pair %.2f deg apart (mean %.2f)\n", az.size(),
              closest, mean);
  EXPECT_GE(closest, 0.3 * mean) << "two keyframes from one viewpoint";
  EXPECT_EQ(az.size(), 12u);
}

TEST(Keyframes, BadVideosAreOneSentence) {
  const fs::path dir = Scratch();
  for (const char* d : {"two_frames", "object_frames"}) fs::remove_all(dir / d);
  // Two frames.
  const std::string two = (dir / "two.mp4").string();
  {
    VideoWriter w(two, 320, 240, VideoWriterOptions());
    for (int i = 0; i < 2; ++i) w.Write(cv::Mat(240, 320, CV_8UC3, cv::Scalar(40 * i, 80, 120)));
    w.Close();
  }
  FramesStageOptions f;
  f.video_path = two;
  f.out_dir = (dir / "two_frames").string();
  f.frames_json = (dir / "two.json").string();
  try {
    RunFramesStage(f);
    FAIL() << "a 2-frame video was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("has 2 frames"), std::string::npos) << e.what();
  }
  // A moving texture with no face in it.
  const std::string object = (dir / "object.mp4").string();
  {
    VideoWriter w(object, 320, 240, VideoWriterOptions());
    cv::Mat noise(480, 960, CV_8UC3);
    cv::randu(noise, cv::Scalar::all(0), cv::Scalar::all(255));
    cv::GaussianBlur(noise, noise, cv::Size(0, 0), 2);
    for (int i = 0; i < 45; ++i) w.Write(noise(cv::Rect(8 * i, 100, 320, 240)).clone());
    w.Close();
  }
  f.video_path = object;
  f.out_dir = (dir / "object_frames").string();
  f.frames_json = (dir / "object.json").string();
  f.model_path = FACEMVS_MODEL_FILE;
  f.keyframes.frames = 10;
  try {
    RunFramesStage(f);
    FAIL() << "a video without a face was accepted with a face model";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--no-model"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(f.out_dir));
  // Without a model it is an object: keyframes by optical flow.
  f.model_path = "";
  const FramesSummary s = RunFramesStage(f);
  EXPECT_EQ(s.decoded, 45);
  EXPECT_EQ(s.chosen, 10);
  EXPECT_EQ(ListDirectory(f.out_dir).size(), 10u);
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(f.frames_json));
  EXPECT_EQ(j["viewpoint_units"], "flow pixels");
  EXPECT_EQ(j["keyframes"].size(), 10u);
}

}  // namespace
}  // namespace facemvs
