// Photometric refinement of the camera poses on the subject before the full-size matching.
// Textured points of a first, coarse surface are matched across the views by warping each
// reference patch into the other views through the point's tangent plane (the plane-induced
// homography of Hartley & Zisserman, ch. 13) and searching a small 2D offset for the best
// NCC; a bundle adjustment (Ceres) of the poses and points over these matches then moves each
// view to where the photos put it. Unlike the depth maps, whose search runs along the epipolar
// lines the poses define, the 2D search sees errors across them too: the residual error of
// cameras recovered from landmarks and few features on smooth skin, and a subject's sway.
#pragma once

#include <map>
#include <string>
#include <opencv2/core.hpp>

#include "facemvs/core/rigid.h"
#include "facemvs/core/sparse_model.h"

namespace facemvs {

struct PhotometricRefinementOptions {
  int samples_per_view = 400;      // textured points per reference view, spread over a grid
  int views_per_point = 4;         // each matched in this many nearest other views at most
  int patch_radius = 7;            // of the compared patch, full-size pixels
  int search_radius = 5;           // the 2D offset searched around the predicted position, px
  double min_ncc = 0.8;            // a match below this is not used
  double max_view_angle_deg = 50;  // views farther apart around the point are not matched
  double huber_px = 1.0;           // robust loss of the adjustment
  // Weak priors that hold the gauge (the poses' common motion and the metric scale).
  double rotation_prior_deg = 0.25;
  double translation_prior_fraction = 0.003;  // of the view's distance to its points
  int rounds = 2;  // match, adjust, match again from the adjusted poses, adjust
  // When an adjustment of the points alone explains each view's matches to within this
  // (median, px), every view keeps its pose (0: always adjust). Not with refine_focal: a focal
  // length off by a few percent barely shows against the points.
  double agree_px = 0.15;
  // A correction larger than this is not applied (a match went wrong): the view keeps its pose.
  double max_rotation_deg = 1.0;
  double max_translation_fraction = 0.02;
  // Each camera's focal length too, one scale shared by its views (at least 3): recovered
  // cameras leave it 0-3 % off (the landmarks' metric shape, two-view tracks), which no pose
  // corrects, and the subject then comes out as much too small or too large against the
  // cameras. Off by default: it halves that error on the scan but cost a 16-view realistic
  // face 1.1 dB of held-out PSNR (README, "Depth").
  bool refine_focal = false;
  double max_focal_change = 0.05;  // a camera whose scale leaves 1 +- this keeps its views
  void Check() const;
};

// The corrections: cam_from_world per refined image id (views not refined are absent), and
// the scale of fx and fy per camera id whose focal length was refined.
struct PhotometricRefinement {
  std::map<int, Rigid3d> cam_from_world;
  std::map<int, double> focal_scale;
};

struct PhotometricRefinementSummary {
  int views = 0, refined = 0;
  int points = 0, observations = 0;  // of the last round
  double offset_median_px = 0;       // of the first round's matches from the predictions
  double residual_median_px = 0;     // reprojection error after the last adjustment
  double points_only_residual_px = 0;  // the first round's, with only the points adjusted
  int agreeing = 0;  // views the points alone explained (all of them: no pose adjusted)
  double rotation_median_deg = 0, translation_median = 0;  // of the corrections applied
  double match_seconds = 0, adjust_seconds = 0;
  std::map<std::string, double> focal_scales;  // per camera id, as applied
};

// The coarse surface of one view: depth (CV_32F, 0 = none) and normals (CV_32FC3, camera
// coordinates, towards the camera) of the view's camera in `coarse`.
struct CoarseView {
  cv::Mat depth, normal;
};

// `model` holds the full-size pinhole cameras of `gray` (CV_32F in [0, 1], keyed by image id);
// `coarse` the same images' cameras at the size of the coarse maps.
PhotometricRefinement RefinePosesPhotometric(const SparseModel& model,
                                             const std::map<int, cv::Mat>& gray,
                                             const SparseModel& coarse,
                                             const std::map<int, CoarseView>& views,
                                             const PhotometricRefinementOptions& options,
                                             PhotometricRefinementSummary* summary = nullptr);

}  // namespace facemvs
