// What the depth methods share (private header): source-view ranking, medians, grey input
// images.
#pragma once

#include <algorithm>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <utility>
#include <vector>

namespace facemvs::mvs_internal {

// The ids of the n candidates with the smallest keys (key, image id), best first.
inline std::vector<int> BestCandidates(std::vector<std::pair<double, int>> candidates, int n) {
  std::sort(candidates.begin(), candidates.end());
  std::vector<int> out;
  for (size_t i = 0; i < candidates.size() && static_cast<int>(i) < n; ++i) {
    out.push_back(candidates[i].second);
  }
  return out;
}

// The median (0 for none); takes a copy to partially sort.
inline double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

// Grey float image in [0, 1] from 8-bit or float, grey or BGR.
inline cv::Mat ToGrayFloat(const cv::Mat& image) {
  cv::Mat gray = image;
  if (image.channels() == 3) cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
  cv::Mat out;
  gray.convertTo(out, CV_32F, gray.depth() == CV_8U ? 1.0 / 255 : 1.0);
  return out;
}

}  // namespace facemvs::mvs_internal
