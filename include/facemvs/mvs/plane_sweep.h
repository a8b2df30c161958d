// Plane-sweep multi-view stereo on the CPU (Collins, "A Space-Sweep Approach to True
// Multi-Image Matching", CVPR 1996; Gallup et al., "Real-Time Plane-Sweeping Stereo with
// Multiple Sweeping Directions", CVPR 2007): fronto-parallel planes in inverse depth, zero-mean
// normalized cross-correlation from running sums, the best k of K source views, winner take
// all with parabolic sub-plane refinement.
#pragma once

#include <opencv2/core/mat.hpp>
#include <string>
#include <vector>

#include "facemvs/core/dense_io.h"
#include "facemvs/core/sparse_model.h"

namespace facemvs {

struct PlaneSweepOptions {
  int num_planes = 192;
  int window = 9;            // ZNCC window side (odd)
  int num_sources = 6;       // K source views per reference view
  int best_k = 3;            // costs averaged over the best k sources (occlusion robust)
  double min_angle_deg = 5;  // source views chosen by triangulation angle
  double max_angle_deg = 45;
  double max_cost = 0.6;     // 1 - ZNCC above this is no match
  double min_texture = 0.004;  // reference window standard deviation below this: no depth
  void Check() const;
};

// Source views for a reference image: angle between the optical axes within the limits, the
// closest in angle to 15 degrees first.
std::vector<int> SelectSourceViews(const SparseModel& model, int ref_image_id,
                                   const PlaneSweepOptions& options);

struct DepthRange {
  double min_depth = 0, max_depth = 0;
};

struct DepthMapResult {
  cv::Mat depth;  // CV_32F, metres along the optical axis, 0 = none
  cv::Mat cost;   // CV_32F, aggregated 1 - ZNCC of the winner
  double evaluations = 0;  // pixel x hypothesis x source view cost evaluations, both passes
};

// Depth is computed only where `mask` (CV_8U, optional) is non-zero.
// Images are undistorted 8-bit or float grey (pinhole cameras in `model`), keyed by image id.
DepthMapResult ComputeDepthMap(const SparseModel& model, const std::map<int, cv::Mat>& gray,
                               int ref_image_id, const std::vector<int>& sources,
                               const DepthRange& range, const PlaneSweepOptions& options,
                               const cv::Mat& mask = cv::Mat());

struct ConsistencyOptions {
  double max_reprojection_px = 1.0;
  double max_relative_depth = 0.01;
  int min_consistent = 2;
  // A view with k sources asks min(min_consistent, max(1, k - 2)) of them: on a sparse capture
  // (2-3 sources, 20-40 degrees apart) the farthest often does not see the pixel, and fusion
  // asks for 3 agreeing views in any case.
  bool fewer_for_few_sources = true;
  void Check() const;
};

// Keeps depths that at least min_consistent source depth maps confirm by forward-backward
// reprojection (fewer where the view has few sources, see fewer_for_few_sources). With `graph`,
// also records which sources (by image id) confirmed each kept pixel.
cv::Mat FilterConsistent(const SparseModel& model, const std::map<int, cv::Mat>& depths,
                         int ref_image_id, const std::vector<int>& sources,
                         const ConsistencyOptions& options, ConsistencyGraph* graph = nullptr);

// Per-pixel normals from the depth map (camera coordinates, towards the camera), CV_32FC3.
cv::Mat NormalsFromDepth(const Camera& camera, const cv::Mat& depth);

}  // namespace facemvs
