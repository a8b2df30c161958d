// Which photo pairs COLMAP matches in full. Exhaustive
// matching costs n(n-1)/2 full matches of 8,192 SIFT features (about 1 s each on 2 cores:
// 24 photos took 4.7 min, 67 would take 37); most pairs of a walk round a subject do not
// overlap. A look at small copies (a few SIFT features, a fundamental matrix) scores every pair
// in a fraction of that, and each photo keeps its best-scoring partners, in the manner of
// retrieval-based matching (Schoenberger & Frahm, "Structure-from-Motion Revisited", CVPR 2016,
// Sec. 4.1) without a vocabulary tree (none ships with Debian's COLMAP).
#pragma once

#include <opencv2/core.hpp>
#include <vector>

namespace facemvs {

struct PairSelectionOptions {
  int max_side = 640;       // longer side of the copies looked at, pixels
  int max_features = 1000;  // SIFT features per copy (strongest first)
  // Each photo keeps this many partners, best-scoring first (more where partners pick it); a
  // walk of 24 photos over 180 degrees has about 12 within 45 degrees of each.
  int neighbours = 12;
  int min_inliers = 12;      // a pair scoring fewer is not a partner (unless the tree needs it)
  double ratio = 0.8;        // Lowe's ratio test
  double epipolar_px = 1.5;  // RANSAC threshold of the fundamental matrix, in the copies
  void Check() const;
};

struct ScoredPair {
  int a = 0, b = 0;  // a < b, indices into the images given
  int inliers = 0;   // verified matches between the copies
};

// Every pair's score: matches passing the ratio test both ways that a fundamental matrix
// (RANSAC, seeded per pair, so the result does not depend on the thread count) verifies.
// `grays` are 8-bit single-channel copies at most max_side long; `masks` is empty or holds one
// 8-bit mask per copy (features only where non-zero).
std::vector<ScoredPair> ScoreImagePairs(const std::vector<cv::Mat>& grays,
                                        const std::vector<cv::Mat>& masks,
                                        const PairSelectionOptions& options);

// The pairs to match in full: each image's `neighbours` best partners scoring at least
// min_inliers, and a maximum spanning tree of the scores, so that every image stays joined
// to the others through its best links even where all its scores are low. Sorted by (a, b).
std::vector<ScoredPair> SelectImagePairs(int num_images, const std::vector<ScoredPair>& scored,
                                         const PairSelectionOptions& options);

}  // namespace facemvs
