// COLMAP's dense-map binary format (depth_maps/*.bin, normal_maps/*.bin): a text header
// "width&height&channels&" followed by float32 little-endian values, channel-major then
// row-major.
#pragma once

#include <iosfwd>
#include <opencv2/core/mat.hpp>
#include <string>

namespace facemvs {

// Reads into CV_32F (1 channel) or CV_32FC3.
cv::Mat ReadDenseMap(std::istream& in, const std::string& source);
cv::Mat ReadDenseMapFile(const std::string& path);
void WriteDenseMap(const cv::Mat& map, std::ostream& out);
void WriteDenseMapFile(const cv::Mat& map, const std::string& path);

}  // namespace facemvs
