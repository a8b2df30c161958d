#include "matching.h"

#include <opencv2/features2d.hpp>

#include "facemvs/core/rng.h"

namespace facemvs::sfm_internal {

std::vector<std::pair<int, int>> MutualRatioMatches(const cv::Mat& a, const cv::Mat& b,
                                                    double ratio) {
  std::vector<std::pair<int, int>> out;
  if (a.rows < 2 || b.rows < 2) return out;
  // FLANN's randomised k-d trees draw from OpenCV's per-thread generator, whose state would
  // depend on which pairs the pool thread matched before: the same photos gave 22,259 and
  // 22,265 matches in two runs. Each index is built from one seed; the caller's generator is
  // left as it was.
  cv::FlannBasedMatcher matcher;
  std::vector<std::vector<cv::DMatch>> ab, ba;
  {
    ScopedRngSeed seeded(0x5eed);
    matcher.knnMatch(a, b, ab, 2);
    seeded.Reseed(0x5eed);
    matcher.knnMatch(b, a, ba, 2);
  }
  const auto passes = [ratio](const std::vector<cv::DMatch>& m) {
    return m.size() == 2 && m[0].distance < ratio * m[1].distance;
  };
  std::vector<int> back(b.rows, -1);
  for (const auto& m : ba) {
    if (passes(m)) back[m[0].queryIdx] = m[0].trainIdx;
  }
  for (const auto& m : ab) {
    if (passes(m) && back[m[0].trainIdx] == m[0].queryIdx) {
      out.emplace_back(m[0].queryIdx, m[0].trainIdx);
    }
  }
  return out;
}

}  // namespace facemvs::sfm_internal
