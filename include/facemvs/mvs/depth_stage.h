// The depth stage over a workspace: undistorted images and cameras in COLMAP's dense layout
// (WS/dense/images, WS/dense/sparse), photometric and geometrically consistent depth and
// normal maps in WS/dense/stereo/{depth_maps,normal_maps}/NAME.{photometric,geometric}.bin,
// confidence in WS/dense/stereo/confidence_maps/NAME.bin, and patch-match.cfg / fusion.cfg so
// that `colmap stereo_fusion` reads them.
#pragma once

#include <string>
#include <vector>

#include "facemvs/mvs/plane_sweep.h"

namespace facemvs {

struct DepthStageOptions {
  std::string workspace;
  int max_image_size = 1600;  // longer side of the images stereo runs on
  PlaneSweepOptions sweep;
  ConsistencyOptions consistency;
  // Depth range margin around what sparse points, 3D landmarks or the camera arrangement say.
  double range_margin = 0.1;
  bool use_masks = true;  // WS/masks/STEM.png limit depth to the face where present
  void Check() const;
};

struct DepthStageSummary {
  int views = 0;
  std::vector<std::string> skipped;  // no source view within the angle limits
  double seconds = 0;
  double evaluations_per_second = 0;  // pixel x hypothesis x source view, both passes
  std::string range_source;           // "sparse points", "3D landmarks" or "camera arrangement"
};

DepthStageSummary RunDepthStage(const DepthStageOptions& options);

}  // namespace facemvs
