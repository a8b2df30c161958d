#include "matching.h"

#include <opencv2/features2d.hpp>

namespace facemvs::sfm_internal {

std::vector<std::pair<int, int>> MutualRatioMatches(const cv::Mat& a, const cv::Mat& b,
                                                    double ratio) {
  std::vector<std::pair<int, int>> out;
  if (a.rows < 2 || b.rows < 2) return out;
  cv::FlannBasedMatcher matcher;
  std::vector<std::vector<cv::DMatch>> ab, ba;
  matcher.knnMatch(a, b, ab, 2);
  matcher.knnMatch(b, a, ba, 2);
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
