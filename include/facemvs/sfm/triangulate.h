// Sparse points for known cameras (an imported calibration or rig, a reference model without
// points): SIFT features (Lowe, IJCV 2004) matched between views that look at the same part
// of the scene, kept where they agree with the known epipolar geometry, joined into tracks
// and triangulated. What COLMAP's point_triangulator does, without a database. The points
// give the depth stage its ranges and the evaluation its subject.
#pragma once

#include <string>

#include "facemvs/core/sparse_model.h"

namespace facemvs {

struct KnownPoseTriangulationOptions {
  int max_image_size = 1600;  // SIFT runs on copies at most this large
  int max_features = 6000;
  double sift_contrast = 0.02;   // OpenCV's contrast threshold
  int neighbours = 6;            // pairs: each view with its nearest views by viewing direction
  double max_pair_angle_deg = 50;
  double ratio = 0.8;            // Lowe's ratio test
  double epipolar_px = 2;        // largest distance to the known epipolar line
  double max_reprojection_px = 2;
  double min_angle_deg = 1.5;    // smallest triangulation angle of a track
  // Pairs by appearance too, whatever their poses say: each view with the views whose few
  // strongest features match best. They reveal cameras whose poses disagree with the photos.
  int appearance_pairs = 4;
  int appearance_features = 600;
  // A pair overlaps when a fundamental matrix fitted to its matches alone (RANSAC) keeps this
  // many; its poses agree when half of those also lie on the known epipolar lines.
  int min_overlap_inliers = 40;
  void Check() const;
};

struct KnownPoseTriangulationSummary {
  // Views whose poses disagree with what the photos show: linked to the largest group of
  // mutually consistent views only by pairs that overlap but break the known epipolar
  // geometry (a sub-model in another frame). They take no part in the points.
  std::vector<std::string> inconsistent;
  int pairs = 0;
  int64_t matches = 0;  // verified matches over all pairs
  int64_t points = 0;
  double seconds = 0;
};

// Replaces the points of `model` (whose cameras and poses stay as they are) with triangulated
// tracks. Photos are read from `images_dir` by image name and must have their cameras' sizes.
KnownPoseTriangulationSummary TriangulateKnownPoses(const std::string& images_dir,
                                                    const KnownPoseTriangulationOptions& options,
                                                    SparseModel* model);

}  // namespace facemvs
