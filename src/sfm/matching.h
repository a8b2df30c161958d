// Descriptor matching shared by the sfm module's own matchers (private header).
#pragma once

#include <opencv2/core.hpp>
#include <utility>
#include <vector>

namespace facemvs::sfm_internal {

// Matches that pass Lowe's ratio test both ways and pick each other (query index into `a`,
// train index into `b`).
std::vector<std::pair<int, int>> MutualRatioMatches(const cv::Mat& a, const cv::Mat& b,
                                                    double ratio);

}  // namespace facemvs::sfm_internal
