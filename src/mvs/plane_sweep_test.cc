#include "facemvs/mvs/plane_sweep.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"
#include "test_scenes.h"

namespace facemvs {
namespace {

using test::MakeSurface;
using test::Render;
using test::Scene;

class PlaneSweepScene : public ::testing::TestWithParam<bool> {};

// Issue 5, analytic scenes: median depth error <= 0.05 % of the depth.
TEST_P(PlaneSweepScene, MedianDepthErrorBelowFiveHundredthsOfAPercent) {
  const Scene s = Render(MakeSurface(GetParam()), {0.0, -16.0, -8.0, 8.0, 16.0});
  PlaneSweepOptions o;
  o.num_planes = 128;
  const std::vector<int> sources = SelectSourceViews(s.model, 1, o);
  ASSERT_EQ(sources.size(), 4u);
  const DepthMapResult r = ComputeDepthMap(s.model, s.images, 1, sources, {0.4, 0.9}, o);
  std::vector<double> errors;
  int truth_pixels = 0;
  for (int y = 0; y < 480; ++y) {
    for (int x = 0; x < 640; ++x) {
      const float t = s.depths.at(1).at<float>(y, x);
      if (t <= 0) continue;
      ++truth_pixels;
      const float d = r.depth.at<float>(y, x);
      if (d > 0) errors.push_back(std::abs(d - t) / t);
    }
  }
  ASSERT_GT(errors.size(), 1000u);
  std::sort(errors.begin(), errors.end());
  const double median = errors[errors.size() / 2];
  std::printf("%s: %zu of %d pixels with depth, median relative error %.2e, 90%% %.2e\n",
              GetParam() ? "plane" : "sphere", errors.size(), truth_pixels, median,
              errors[errors.size() * 9 / 10]);
  EXPECT_LE(median, 5e-4);
  EXPECT_GT(errors.size(), 0.6 * truth_pixels);
}

INSTANTIATE_TEST_SUITE_P(PlaneAndSphere, PlaneSweepScene, ::testing::Bool(),
                         [](const auto& info) { return info.param ? "plane" : "sphere"; });

// The fraction of the reference's depth pixels the filter keeps.
double KeptFraction(const Scene& s, const std::map<int, cv::Mat>& depths,
                    const std::vector<int>& sources, const ConsistencyOptions& o) {
  const cv::Mat kept = FilterConsistent(s.model, depths, 1, sources, o);
  return static_cast<double>(cv::countNonZero(kept > 0)) / cv::countNonZero(depths.at(1) > 0);
}

// A view with few sources asks fewer of them to confirm: with 2 sources, the one that sees the
// pixel is enough; with 4, two must. Wrong depths are dropped either way.
TEST(FilterConsistent, FewerConfirmationsForFewSources) {
  const Scene s = Render(MakeSurface(false), {0.0, -12.0, 12.0, -24.0, 24.0});
  std::map<int, cv::Mat> depths = s.depths;
  depths[3] = cv::Mat::zeros(depths[3].size(), CV_32F);  // a source with a hole everywhere
  ConsistencyOptions o;
  ASSERT_EQ(o.min_consistent, 2);
  ASSERT_TRUE(o.fewer_for_few_sources);
  const double two_sources = KeptFraction(s, depths, {2, 3}, o);
  const double four_sources = KeptFraction(s, depths, {2, 3, 4, 5}, o);
  ConsistencyOptions strict = o;
  strict.fewer_for_few_sources = false;
  const double two_strict = KeptFraction(s, depths, {2, 3}, strict);
  depths[5] = cv::Mat::zeros(depths[5].size(), CV_32F);  // 4 sources, only 2 and 4 confirm
  const double four_two_holes = KeptFraction(s, depths, {2, 3, 4, 5}, o);
  depths[4] = cv::Mat::zeros(depths[4].size(), CV_32F);  // 4 sources, only 2 confirms
  const double four_one_confirms = KeptFraction(s, depths, {2, 3, 4, 5}, o);
  std::map<int, cv::Mat> wrong = s.depths;
  wrong[1] = s.depths.at(1) * 1.03;
  const double wrong_kept = KeptFraction(s, wrong, {2, 3}, o);
  std::printf(
      "kept: 2 sources %.3f (strict %.3f), 4 sources %.3f, with 2 holes %.3f, 3 holes "
      "%.3f, 3%% too deep %.3f\n",
      two_sources, two_strict, four_sources, four_two_holes, four_one_confirms, wrong_kept);
  EXPECT_GT(two_sources, 0.9);
  EXPECT_EQ(two_strict, 0.0);
  EXPECT_GT(four_sources, 0.9);
  EXPECT_GT(four_two_holes, 0.8);
  EXPECT_EQ(four_one_confirms, 0.0);
  EXPECT_LT(wrong_kept, 0.01);
}

}  // namespace
}  // namespace facemvs
