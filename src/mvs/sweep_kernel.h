// Private to the mvs module: the fused warp + ZNCC + best-k + winner-take-all inner loop of
// the plane sweep. Rows are processed in strips that stay in the L2 cache; window sums run
// vertically over a ring of rows and horizontally as running sums, so the cost per pixel and
// hypothesis does not grow with the window.
#pragma once

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>
#include <vector>

namespace facemvs::internal {

struct SweepSource {
  cv::Mat gray;  // CV_32F, centred (intensity - 0.5)
  // Source pixel index (OpenCV convention) of reference pixel index (x, y) at inverse depth
  // w: the dehomogenised m * (x, y, 1) + w * b.
  Eigen::Matrix3d m;
  Eigen::Vector3d b;
};

struct SweepInput {
  cv::Mat ref;                 // CV_32F, centred
  cv::Mat ref_mean, ref_var;   // CV_32F window statistics of `ref`
  cv::Mat active;              // CV_8U, non-zero where a depth is wanted (empty: everywhere)
  std::vector<SweepSource> sources;
  int window = 9;
  int best_k = 3;
  int num_hypotheses = 0;
  // Inverse depth of hypothesis h at pixel (x, y): base(x, y) + offsets[h], base = 0 when empty.
  cv::Mat base_inverse_depth;  // CV_32F or empty
  std::vector<double> offsets;
};

struct SweepOutput {
  cv::Mat best;                // CV_32S, winning hypothesis, -1 = none
  cv::Mat cost;                // CV_32F, its aggregated cost (1 - ZNCC, best k of K)
  cv::Mat cost_before, cost_after;  // costs of hypotheses best - 1 and best + 1 (2 = none)
  double evaluations = 0;      // pixel x hypothesis x source view cost evaluations
};

SweepOutput Sweep(const SweepInput& input);

}  // namespace facemvs::internal
