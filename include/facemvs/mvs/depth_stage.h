// The depth stage over a workspace: undistorted images and cameras in COLMAP's dense layout
// (WS/dense/images, WS/dense/sparse), photometric and geometrically consistent depth and
// normal maps in WS/dense/stereo/{depth_maps,normal_maps}/NAME.{photometric,geometric}.bin,
// confidence in WS/dense/stereo/confidence_maps/NAME.bin, and patch-match.cfg / fusion.cfg so
// that `colmap stereo_fusion` reads them.
#pragma once

#include <string>
#include <vector>

#include "facemvs/mvs/patch_match.h"
#include "facemvs/mvs/photometric_refinement.h"
#include "facemvs/mvs/plane_sweep.h"
#include "facemvs/mvs/view_alignment.h"

namespace facemvs {

struct DepthStageOptions {
  std::string workspace;
  int max_image_size = 1600;  // longer side of the images stereo runs on
  // patchmatch: slanted planes, propagation, coarse to fine (real photos); sweep: the
  // fronto-parallel plane sweep (faster on sharp, close views).
  std::string method = "patchmatch";
  PatchMatchOptions patch_match;
  PlaneSweepOptions sweep;
  ConsistencyOptions consistency;
  // Depth range margin around what sparse points, 3D landmarks or the camera arrangement say.
  double range_margin = 0.1;
  bool use_masks = true;  // WS/masks/STEM.png limit depth to the face where present
  // Depth only where the ray meets the subject's sphere (from the sparse points most cameras
  // frame, or the 3D landmarks), in the depth range it spans.
  bool use_subject = true;
  // patchmatch: before the full-size matching, a quick pass at align_max_size and the views
  // aligned to each other (the subject's sway between shots, small camera errors); the dense
  // model (WS/dense/sparse) carries the corrected poses, and the full-size matching starts
  // from that pass's planes instead of coarser pyramid levels.
  bool align_views = true;
  int align_max_size = 480;
  // The quick pass's PatchMatch window half side (its step is the full-size pass's). 5 while
  // the full-size pass has 4: on 24 swaying realistic photos of identity 1 at 1600x1200 the
  // cameras refined against the subject were 0.109 degrees with 4 here, 0.089 with 5.
  int align_window_radius = 5;
  ViewAlignmentOptions alignment;
  // ... then the poses refined photometrically on the quick pass's surface (needs align_views).
  bool refine_poses = true;
  PhotometricRefinementOptions refinement;
  void Check() const;
};

struct DepthStageSummary {
  int views = 0;
  std::vector<std::string> skipped;  // no source view within the angle limits
  double seconds = 0;
  double evaluations_per_second = 0;  // pixel x hypothesis x source view, both passes
  // "subject sphere from ...", "sparse points", "3D landmarks" or "camera arrangement"
  std::string range_source;
  ViewAlignmentSummary alignment;
  PhotometricRefinementSummary refinement;
};

DepthStageSummary RunDepthStage(const DepthStageOptions& options);

}  // namespace facemvs
