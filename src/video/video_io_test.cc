#include "facemvs/video/video_io.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"

namespace facemvs {
namespace {
namespace fs = std::filesystem;

fs::path Scratch(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / "video_io_test";
  fs::create_directories(dir);
  return dir / name;
}

// A textured frame with a bright square that moves, and a mark in the top-left corner.
cv::Mat TestFrame(int w, int h, int i) {
  cv::Mat m(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uchar>(100 + 60 * std::sin(x * 0.1)),
                                        static_cast<uchar>(100 + 60 * std::cos(y * 0.13)), 90);
    }
  }
  cv::rectangle(m, cv::Rect(20 + 3 * i, h / 2, 30, 30), cv::Scalar(250, 250, 250), cv::FILLED);
  cv::rectangle(m, cv::Rect(0, 0, 24, 24), cv::Scalar(0, 0, 255), cv::FILLED);
  return m;
}

double Psnr(const cv::Mat& a, const cv::Mat& b) { return cv::PSNR(a, b); }

void WriteVideo(const fs::path& path, int w, int h, int frames, int rotation = 0) {
  VideoWriterOptions o;
  o.fps = 30;
  o.bitrate_mbps = 4;
  o.rotation_deg = rotation;
  VideoWriter writer(path.string(), w, h, o);
  for (int i = 0; i < frames; ++i) writer.Write(TestFrame(w, h, i));
  writer.Close();
}

TEST(VideoIo, WritesH264AndReadsEveryFrameBack) {
  const fs::path path = Scratch("round.mp4");
  WriteVideo(path, 320, 240, 45);
  VideoReader reader(path.string());
  EXPECT_EQ(reader.Info().width, 320);
  EXPECT_EQ(reader.Info().height, 240);
  EXPECT_NEAR(reader.Info().fps, 30, 1e-6);
  EXPECT_TRUE(reader.Info().codec == "avc1" || reader.Info().codec == "h264")
      << reader.Info().codec;
  cv::Mat frame;
  double t = 0, last_t = -1;
  int n = 0;
  double worst = 1e9;
  while (reader.Read(&frame, &t)) {
    EXPECT_GT(t, last_t);
    last_t = t;
    worst = std::min(worst, Psnr(frame, TestFrame(320, 240, n)));
    ++n;
  }
  EXPECT_EQ(n, 45);
  EXPECT_NEAR(last_t, 44 / 30.0, 1e-3);
  EXPECT_GT(worst, 30) << "4 Mbit/s at 320x240 is near lossless";
}

TEST(VideoIo, PortraitPhoneVideoComesOutUpright) {
  // Stored landscape, shown portrait: the frames read are the upright ones given.
  const fs::path path = Scratch("portrait.mp4");
  WriteVideo(path, 240, 320, 10, 90);
  VideoReader reader(path.string());
  EXPECT_EQ(reader.Info().rotation_deg, 90);
  EXPECT_EQ(reader.Info().width, 240);
  EXPECT_EQ(reader.Info().height, 320);
  cv::Mat frame;
  ASSERT_TRUE(reader.Read(&frame));
  ASSERT_EQ(frame.cols, 240);
  ASSERT_EQ(frame.rows, 320);
  EXPECT_GT(Psnr(frame, TestFrame(240, 320, 0)), 28);
}

TEST(VideoIo, BrokenFilesAreOneSentence) {
  const fs::path missing = Scratch("missing.mp4");
  fs::remove(missing);
  const fs::path text = Scratch("text.mp4");
  std::ofstream(text) << "not a video\n";
  const fs::path empty = Scratch("empty.mp4");
  std::ofstream(empty).flush();
  // Truncated: MP4 keeps its index at the end, so a cut file has none.
  const fs::path cut = Scratch("cut.mp4");
  WriteVideo(cut, 320, 240, 30);
  fs::resize_file(cut, fs::file_size(cut) / 2);
  for (const fs::path& p : {missing, text, empty, cut}) {
    try {
      VideoReader reader(p.string());
      FAIL() << p << " opened";
    } catch (const Error& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find(p.string()), std::string::npos) << m;
      EXPECT_EQ(std::count(m.begin(), m.end(), '\n'), 0) << m;
    }
  }
}

TEST(VideoIo, AnUnfinishedVideoLeavesNoFile) {
  const fs::path path = Scratch("unfinished.mp4");
  fs::remove(path);
  {
    VideoWriter writer(path.string(), 320, 240, VideoWriterOptions());
    writer.Write(TestFrame(320, 240, 0));
  }
  EXPECT_FALSE(fs::exists(path));
  for (const auto& e : fs::directory_iterator(path.parent_path())) {
    EXPECT_EQ(e.path().string().find("unfinished.mp4.tmp"), std::string::npos);
  }
  EXPECT_THROW(VideoWriter(path.string(), 321, 240, VideoWriterOptions()), Error);
  VideoWriterOptions bad;
  bad.rotation_deg = 45;
  EXPECT_THROW(bad.Check(), Error);
}

}  // namespace
}  // namespace facemvs
