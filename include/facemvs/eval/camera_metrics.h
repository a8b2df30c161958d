// Camera pose errors after the similarity that aligns estimated camera centres to true ones.
#pragma once

#include <nlohmann/json.hpp>
#include <vector>

#include "facemvs/core/sparse_model.h"

namespace facemvs {

struct CameraErrors {
  int matched = 0;  // images present in both models (by name)
  double scale = 1;  // of the aligning similarity
  double rotation_median_deg = 0, rotation_max_deg = 0;
  double center_median_m = 0, center_max_m = 0;
  // Independent of any alignment: angle of R_i R_j^T against the truth over all image pairs.
  double relative_rotation_median_deg = 0;
  // Rotation error after a similarity fitted to the centres and to points on each camera's
  // axes, which also pins the rotations about axes in the plane of a camera arc (poorly
  // conditioned by the centres alone when they lie nearly in one plane).
  double rotation_median_deg_axes_aligned = 0;
  nlohmann::json ToJson() const;
};

CameraErrors CompareCameras(const SparseModel& estimated, const SparseModel& truth);

}  // namespace facemvs
