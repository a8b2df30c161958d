// COLMAP's dense-map binary format (depth_maps/*.bin, normal_maps/*.bin): a text header
// "width&height&channels&" followed by float32 little-endian values, channel-major then
// row-major.
#pragma once

#include <iosfwd>
#include <opencv2/core/mat.hpp>
#include <cstdint>
#include <string>
#include <vector>

namespace facemvs {

// Reads into CV_32F (1 channel) or CV_32FC3.
cv::Mat ReadDenseMap(std::istream& in, const std::string& source);
cv::Mat ReadDenseMapFile(const std::string& path);
void WriteDenseMap(const cv::Mat& map, std::ostream& out);
void WriteDenseMapFile(const cv::Mat& map, const std::string& path);

// COLMAP's consistency graph (consistency_graphs/*.bin), which stereo_fusion follows from
// pixel to pixel: header "width&height&1&", then int32 records (col, row, n, n image indices)
// for every pixel that other views confirm. Image indices count the images of the dense
// model in the order of its images file.
struct ConsistencyGraph {
  int width = 0, height = 0;
  std::vector<int32_t> data;
  void Add(int col, int row, const std::vector<int32_t>& images);
};
void WriteConsistencyGraphFile(const ConsistencyGraph& graph, const std::string& path);

// The views each fused point was seen in (COLMAP's fused.ply.vis): uint64 point count, then
// per point a uint32 count and that many uint32 image indices, little-endian.
using PointVisibility = std::vector<std::vector<uint32_t>>;
PointVisibility ReadVisibility(std::istream& in, const std::string& source);
PointVisibility ReadVisibilityFile(const std::string& path);
void WriteVisibility(const PointVisibility& visibility, std::ostream& out);
void WriteVisibilityFile(const PointVisibility& visibility, const std::string& path);

}  // namespace facemvs
