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

}  // namespace
}  // namespace facemvs
