// PatchMatch multi-view stereo on the CPU: per-pixel slanted planes (depth and normal) found by
// red-black propagation and random refinement (Bleyer et al., "PatchMatch Stereo", BMVC 2011;
// Galliani et al., "Massively Parallel Multiview Stereopsis by Surface Normal Diffusion", ICCV
// 2015), scored by bilateral-weighted NCC over a sparse patch against the best k source views,
// coarse to fine over an image pyramid, with an optional pass that adds a forward-backward
// reprojection cost against the other views' depth maps (Schoenberger et al., "Pixelwise View
// Selection for Unstructured Multi-View Stereo", ECCV 2016). Slanted planes follow surfaces
// seen 20-45 degrees apart, and propagation carries depth across smooth, weakly textured skin
// where a fronto-parallel sweep finds nothing.
#pragma once

#include <map>
#include <opencv2/core/mat.hpp>
#include <vector>

#include "facemvs/core/sparse_model.h"
#include "facemvs/mvs/plane_sweep.h"

namespace facemvs {

struct PatchMatchOptions {
  // Patch half side in pixels of each pyramid level (the depth stage's alignment pass has its
  // own, DepthStageOptions::align_window_radius). 4 (25 samples) rather than 5 (36): on
  // the shared scan 24 views 800x600 the fused accuracy median 0.060 -> 0.052 mm, recall
  // 0.997 both, depth 0.8x the time; on the realistic scan 0.297 -> 0.300 mm, recall at 1 mm
  // 0.965 -> 0.959.
  int window_radius = 4;
  int window_step = 2;       // every step-th pixel of the patch is compared
  double sigma_color = 0.1;  // bilateral weight of an intensity difference (intensities 0-1)
  // Source views per reference view. 4 rather than 6 and one geometric sweep rather than two:
  // on the scan (24 views, 800x600) 2.8x faster for 0.005 mm of median accuracy.
  int num_sources = 4;
  int best_k = 2;            // costs averaged over the best k sources (occlusion robust)
  double min_angle_deg = 3;  // source views by the angle between the optical axes
  double max_angle_deg = 60;
  int levels = 3;            // pyramid levels; the coarsest is 1 / 2^(levels - 1) of the size
  int coarse_iterations = 5; // red-black sweeps at the coarsest level
  int fine_iterations = 2;   // at every finer level
  // At the first level above an earlier result (`init` from a smaller pass), which starts from
  // planes already converged there. 1 on the shared scan: 0.9x the depth time, fused accuracy
  // median 0.063 -> 0.069 mm.
  int resumed_iterations = 2;
  // Far candidates (ACMH) in the sweeps above the coarsest level, which start from converged
  // planes: 4 = every direction in every sweep, 2 = the horizontal pair and the vertical pair
  // in alternate sweeps, 0 = none (the coarsest level always tries all four).
  int fine_far_directions = 4;
  // Geometric pass at full size: adds weight x min(forward-backward error px, max px) per
  // source against the other views' photometric maps (0 iterations: off).
  int geometric_iterations = 1;
  // Far candidates in the geometric pass (as fine_far_directions; in its one sweep, 2 is the
  // horizontal pair). It starts from the photometric pass's converged planes, and its
  // candidates cost the most (the reprojection against every source too). 2 rather than 0 or 4:
  // 10 realistic 1600x1200 photos of the scan, fused recall at 1 mm 0.829 / 0.852 / 0.862
  // (0.0979 / 0.0997 / 0.100 mm); the scan, 24 views 800x600, depth 24.0 / 23.1 / 27.5 s in
  // one quiet round (45.8 / 44.3 / 52.9 CPU s), 0.0529 / 0.0536 / 0.0539 mm.
  int geometric_far_directions = 2;
  double geometric_weight = 0.3;
  double geometric_max_px = 3;
  // Aggregated 1 - NCC above this: no depth. Smooth skin under sensor noise and JPEG matches
  // at NCC 0.3-0.45; what is wrong there the consistency filter and fusion remove (0.55 -> 0.75:
  // fused recall at 1 mm 0.735 -> 0.763 on 10 realistic views of the scan, accuracy unchanged).
  double max_cost = 0.75;
  // The geometric pass judges max_cost on the photometric part of the cost alone: the
  // geometric part chooses among hypotheses, and the consistency filter judges agreement.
  // Judged on the sum, a pixel whose sources have a hole there (2-3 sources on a sparse
  // capture) is lost however well it matches.
  bool geometric_photometric_limit = true;
  uint32_t seed = 1;         // the random hypotheses (results are deterministic per seed)
  void Check() const;
};

struct PatchMatchResult {
  cv::Mat depth;   // CV_32F, metres along the optical axis, 0 = none
  cv::Mat normal;  // CV_32FC3, camera coordinates, towards the camera (0 where no depth)
  cv::Mat cost;    // CV_32F, aggregated cost of the kept hypothesis (2 where none)
  // The hypotheses before the cost limit (what a later geometric pass starts from).
  cv::Mat raw_depth, raw_normal;
  double evaluations = 0;  // pixel x hypothesis x source view cost evaluations
};

// One reference view. `images` are undistorted 8-bit or float grey images keyed by image id,
// with pinhole cameras in `model`. With `source_depths` (the sources' earlier depth maps, by
// image id) and `init` (this view's earlier result), it runs the geometric pass at full size
// starting from `init`. With `init` alone (an earlier result of this view at a smaller size,
// its raw planes in this camera's frame), the pyramid levels no larger than it are skipped and
// the next finer one starts from its planes. Depth is computed only where `mask` (CV_8U,
// optional) is non-zero.
PatchMatchResult ComputePatchMatchDepth(const SparseModel& model,
                                        const std::map<int, cv::Mat>& images, int ref_image_id,
                                        const std::vector<int>& sources, const DepthRange& range,
                                        const PatchMatchOptions& options,
                                        const cv::Mat& mask = cv::Mat(),
                                        const std::map<int, cv::Mat>* source_depths = nullptr,
                                        const PatchMatchResult* init = nullptr);

// Source views for PatchMatch: triangulation angle at the scene point that the reference view
// looks at (`scene_depth` along its axis) within the limits, and that point inside the source
// image; ordered by closeness to 15 degrees.
std::vector<int> SelectPatchMatchSources(const SparseModel& model, int ref_image_id,
                                         double scene_depth, const PatchMatchOptions& options);

}  // namespace facemvs
