#include "facemvs/eval/image_metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"

namespace facemvs {
namespace {

cv::Mat Random(int seed) {
  cv::Mat m(64, 80, CV_32FC3);
  cv::RNG rng(seed);
  rng.fill(m, cv::RNG::UNIFORM, 0.2, 0.8);
  cv::GaussianBlur(m, m, cv::Size(0, 0), 1.0);
  return m;
}

TEST(Psnr, KnownValues) {
  const cv::Mat a = Random(1);
  EXPECT_TRUE(std::isinf(ComputePsnr(a, a)));
  const cv::Mat b = a + cv::Scalar::all(0.1);
  EXPECT_NEAR(ComputePsnr(a, b), 20.0, 1e-5);  // MSE 0.01
  // The mask selects pixels: an error outside it does not count.
  cv::Mat c = a.clone();
  c(cv::Rect(0, 0, 10, 10)) += cv::Scalar::all(0.5);
  cv::Mat mask(a.size(), CV_8U, cv::Scalar(255));
  mask(cv::Rect(0, 0, 10, 10)) = 0;
  EXPECT_TRUE(std::isinf(ComputePsnr(a, c, mask)));
  EXPECT_LT(ComputePsnr(a, c), 30);
  // 8-bit images are scaled to [0, 1].
  cv::Mat a8, b8;
  a.convertTo(a8, CV_8U, 255);
  cv::Mat(a + cv::Scalar::all(10.0 / 255)).convertTo(b8, CV_8U, 255);
  EXPECT_NEAR(ComputePsnr(a8, b8), -10 * std::log10(std::pow(10.0 / 255, 2)), 0.05);
}

TEST(Ssim, IdentityAndOrdering) {
  const cv::Mat a = Random(2);
  EXPECT_NEAR(ComputeSsim(a, a), 1.0, 1e-12);
  cv::Mat noisy1 = a.clone(), noisy2 = a.clone(), n(a.size(), a.type());
  cv::RNG rng(3);
  rng.fill(n, cv::RNG::NORMAL, 0, 0.02);
  noisy1 += n;
  noisy2 += 3 * n;
  const double s1 = ComputeSsim(a, noisy1), s2 = ComputeSsim(a, noisy2);
  EXPECT_LT(s1, 1.0);
  EXPECT_LT(s2, s1);
  EXPECT_GT(s2, 0.0);
  // Symmetric.
  EXPECT_NEAR(ComputeSsim(noisy1, a), s1, 1e-12);
  // A masked comparison of identical content is perfect whatever lies outside the mask.
  cv::Mat other = a.clone();
  other(cv::Rect(0, 0, 30, 64)) = cv::Scalar::all(0);
  cv::Mat mask(a.size(), CV_8U, cv::Scalar(0));
  mask(cv::Rect(40, 0, 40, 64)) = 255;
  EXPECT_NEAR(ComputeSsim(a, other, mask), 1.0, 1e-12);
  // A mask over everything changes nothing, and the inputs are left as they were (an
  // earlier version zeroed them and so reported 1 for any masked pair).
  const cv::Mat a_before = a.clone(), noisy_before = noisy1.clone();
  const cv::Mat all(a.size(), CV_8U, cv::Scalar(255));
  EXPECT_NEAR(ComputeSsim(a, noisy1, all), s1, 1e-12);
  EXPECT_LT(ComputeSsim(a, noisy1, mask), 1.0);
  EXPECT_EQ(cv::norm(a, a_before, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(noisy1, noisy_before, cv::NORM_INF), 0.0);
}

TEST(ImageMetrics, RejectsMismatchedInputs) {
  const cv::Mat a = Random(4);
  EXPECT_THROW(ComputePsnr(a, cv::Mat(10, 10, CV_32FC3)), Error);
  EXPECT_THROW(ComputeSsim(a, cv::Mat()), Error);
  EXPECT_THROW(ComputePsnr(a, a, cv::Mat(a.size(), CV_8U, cv::Scalar(0))), Error);
  EXPECT_THROW(ComputeSsim(cv::Mat(8, 8, CV_32FC3), cv::Mat(8, 8, CV_32FC3)), Error);
}

}  // namespace
}  // namespace facemvs
