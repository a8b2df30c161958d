#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <random>

#include "facemvs/core/error.h"
#include "facemvs/face/masks.h"

namespace facemvs {
namespace {

// A plaster-grey subject (an ellipse with an ear-like bay that holds no features) on a
// grey, textured room, its sparse points projected with 1 px noise, plus strays on the room:
// the mask is the subject's outline.
TEST(SubjectMask, OutlineFromSparsePoints) {
  const int w = 1024, h = 768;
  cv::Mat truth(h, w, CV_8U, cv::Scalar(0));
  cv::ellipse(truth, cv::Point(500, 380), cv::Size(260, 200), 20, 0, 360, cv::Scalar(255),
              cv::FILLED);
  cv::circle(truth, cv::Point(760, 300), 60, cv::Scalar(255), cv::FILLED);  // the ear
  std::mt19937 rng(3);
  std::normal_distribution<float> noise(0, 0.04f);
  cv::Mat image(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const bool subject = truth.at<uint8_t>(y, x) > 0;
      const float base = subject ? 0.72f : 0.5f + 0.1f * std::sin(x * 0.02f) * std::cos(y * 0.015f);
      const float v = std::clamp(base + noise(rng), 0.0f, 1.0f) * 255;
      image.at<cv::Vec3b>(y, x) = cv::Vec3b(v, v, v);
    }
  }
  std::vector<Eigen::Vector2d> points;
  std::uniform_real_distribution<double> ux(0, w), uy(0, h);
  std::normal_distribution<double> jitter(0, 1);
  while (points.size() < 4000) {
    const double x = ux(rng), y = uy(rng);
    // Features on the subject, but none on the ear (smooth, grazing).
    if (truth.at<uint8_t>(static_cast<int>(y), static_cast<int>(x)) == 0 ||
        std::hypot(x - 760, y - 300) < 70)
      continue;
    points.emplace_back(x + jitter(rng), y + jitter(rng));
  }
  for (int i = 0; i < 60; ++i) points.emplace_back(ux(rng), uy(rng));  // the room's few
  // The same mask whatever the thread's generator held, which is left as it was.
  cv::theRNG() = cv::RNG(99);
  const cv::Mat mask = SubjectMask(image, points, SubjectMaskOptions());
  EXPECT_EQ(cv::theRNG().state, cv::RNG(99).state);
  cv::theRNG() = cv::RNG(4242);
  ASSERT_EQ(cv::countNonZero(mask ^ SubjectMask(image, points, SubjectMaskOptions())), 0);
  ASSERT_FALSE(mask.empty());
  const double inter = cv::countNonZero(mask & truth), uni = cv::countNonZero(mask | truth);
  const double missed =
      cv::countNonZero(truth & ~mask) / static_cast<double>(cv::countNonZero(truth));
  const double extra =
      cv::countNonZero(mask & ~truth) / static_cast<double>(cv::countNonZero(truth));
  std::printf("subject mask: IoU %.3f, %.1f %% of the subject missed, %.1f %% extra\n", inter / uni,
              100 * missed, 100 * extra);
  // Measured: IoU 0.955, 4.5 % missed (the ear, half of it beyond GrabCut's band), 0.0 % extra
  // (discs of 2.5 spacings: 0.956, 4.0 %, 0.4 %; of 1.5, their gaps closed as wide: 0.947,
  // 5.3 %, 0.0 %).
  EXPECT_GT(inter / uni, 0.94);
  EXPECT_LT(missed, 0.06);
  EXPECT_LT(extra, 0.005);
}

// A side seen at a grazing angle carries fewer features: the Buddha's neck above its board had
// a quarter of the density of its face (0.24 of the 95th percentile) and fell out of masks cut at
// 0.25, a sixth of each mask left unmeasured. Here a lobe with a quarter of the points.
TEST(SubjectMask, KeepsASparselyFeaturedSide) {
  const int w = 1024, h = 768;
  cv::Mat truth(h, w, CV_8U, cv::Scalar(0)), lobe(h, w, CV_8U, cv::Scalar(0));
  cv::ellipse(truth, cv::Point(450, 384), cv::Size(250, 200), 0, 0, 360, cv::Scalar(255),
              cv::FILLED);
  cv::rectangle(lobe, cv::Rect(650, 250, 180, 270), cv::Scalar(255), cv::FILLED);
  lobe &= ~truth;
  truth |= lobe;
  std::mt19937 rng(5);
  std::normal_distribution<float> noise(0, 0.04f);
  cv::Mat image(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const float base = truth.at<uint8_t>(y, x) ? 0.72f : 0.45f + 0.1f * std::sin(x * 0.03f);
      const float v = std::clamp(base + noise(rng), 0.0f, 1.0f) * 255;
      image.at<cv::Vec3b>(y, x) = cv::Vec3b(v, v, v);
    }
  }
  std::vector<Eigen::Vector2d> points;
  std::uniform_real_distribution<double> ux(0, w), uy(0, h), unit(0, 1);
  while (points.size() < 4000) {
    const int x = static_cast<int>(ux(rng)), y = static_cast<int>(uy(rng));
    if (!truth.at<uint8_t>(y, x) || (lobe.at<uint8_t>(y, x) && unit(rng) > 0.25)) continue;
    points.emplace_back(x + 0.5, y + 0.5);
  }
  for (int i = 0; i < 60; ++i) points.emplace_back(ux(rng), uy(rng));
  const auto lobe_kept = [&](const SubjectMaskOptions& o) {
    const cv::Mat mask = SubjectMask(image, points, o);
    return cv::countNonZero(mask & lobe) / static_cast<double>(cv::countNonZero(lobe));
  };
  SubjectMaskOptions strict;
  strict.density_fraction = 0.25;
  const double kept = lobe_kept(SubjectMaskOptions()), kept_strict = lobe_kept(strict);
  std::printf("sparse side: %.1f %% of it in the mask (%.1f %% with the density cut at 0.25)\n",
              100 * kept, 100 * kept_strict);
  EXPECT_GT(kept, 0.9);
}

TEST(SubjectMask, TooFewPointsGiveNoMask) {
  const cv::Mat image(100, 100, CV_8UC3, cv::Scalar::all(128));
  EXPECT_TRUE(SubjectMask(image, {{10, 10}, {20, 20}}, SubjectMaskOptions()).empty());
  SubjectMaskOptions bad;
  bad.splat_spacings = 0;
  EXPECT_THROW(bad.Check(), Error);
}

}  // namespace
}  // namespace facemvs
