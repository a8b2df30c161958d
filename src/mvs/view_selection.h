// What the depth methods share (private header): source-view ranking, grey input images
// (and core's Median, which they use).
#pragma once

#include <algorithm>
#include <exception>
#include <functional>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <utility>
#include <vector>

#include "facemvs/core/statistics.h"

namespace facemvs::mvs_internal {

// body(i) for i in [0, n) on every core; an exception thrown in a body is kept, and the one of
// the smallest i is rethrown after all have run, so the error reported is the one a loop in
// order would have stopped at.
inline void ParallelForInOrder(int n, const std::function<void(int)>& body) {
  std::vector<std::exception_ptr> failures(n);
  cv::parallel_for_(cv::Range(0, n), [&](const cv::Range& range) {
    for (int i = range.start; i < range.end; ++i) {
      try {
        body(i);
      } catch (...) {
        failures[i] = std::current_exception();
      }
    }
  });
  for (const std::exception_ptr& failure : failures) {
    if (failure) std::rethrow_exception(failure);
  }
}

// The ids of the n candidates with the smallest keys (key, image id), best first.
inline std::vector<int> BestCandidates(std::vector<std::pair<double, int>> candidates, int n) {
  std::sort(candidates.begin(), candidates.end());
  std::vector<int> out;
  for (size_t i = 0; i < candidates.size() && static_cast<int>(i) < n; ++i) {
    out.push_back(candidates[i].second);
  }
  return out;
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
