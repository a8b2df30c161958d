// Face landmark files of a workspace (WS/landmarks/STEM.txt, WS/landmarks3d.txt), shared by
// the stages that write them (face) and those that read them (mvs, morph).
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "facemvs/core/sparse_model.h"

namespace facemvs {

constexpr int kNumLandmarks = 68;
using Landmarks2D = std::array<Eigen::Vector2d, kNumLandmarks>;

struct Landmark3D {
  int id = 0;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  std::vector<int> image_ids;  // views used
  double rms_px = 0;
};

// Text files: 68 rows "x y"; landmarks3d.txt rows "id x y z views rms".
void WriteLandmarks(const Landmarks2D& points, const std::string& path);
Landmarks2D ReadLandmarks(const std::string& path);
void WriteLandmarks3D(const std::vector<Landmark3D>& landmarks, const SparseModel& model,
                      const std::string& path);
std::vector<Landmark3D> ReadLandmarks3D(const std::string& path);

}  // namespace facemvs
