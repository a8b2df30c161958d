// Face-aware camera recovery for captures where COLMAP finds too few matches on smooth skin:
// each view's pose from its 68 landmarks against a 3D morphable model's mean landmarks (PnP
// with RANSAC), bundle adjustment of all poses with the model's identity and expression
// coefficients and the 3D landmarks (Blanz & Vetter 1999 priors), then SIFT matches (Lowe,
// IJCV 2004) verified by the epipolar geometry, triangulated and adjusted together with the
// landmarks; views without a detected face register by PnP against those points.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "facemvs/core/camera.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/face/landmarks.h"

namespace facemvs {

struct FaceSfmOptions {
  // 3DMM in the Basel Face Model 2017 layout with an ibug68 landmark list.
  std::string model_path;
  LandmarkDetectorOptions detector;
  // Without a calibration: focal length guess as a multiple of the longer image side (1.37 is
  // a 40 degree horizontal field of view at 4:3), refined with the feature tracks.
  double focal_guess = 1.2;
  bool refine_focal = true;  // ignored with a calibration
  // Model coefficients refined with the poses (clamped to the model's).
  int identity_modes = 40;
  int expression_modes = 20;
  // Noise of a detected landmark (dlib on 800x600 photos: about 3 px), and how far the
  // detector's point may sit from the model's landmark vertex (its definition differs).
  double landmark_sigma_px = 3;
  double landmark_offset_sigma_m = 0.003;
  // Weight of the landmarks (relative to the above) in adjustments with feature tracks.
  double landmark_weight_with_features = 0.3;
  // Jaw-line landmarks 0-16 follow the silhouette in turned views: used only up to this angle.
  double contour_max_yaw_deg = 25;
  // SIFT on the photos (masked to the face's neighbourhood where landmarks are known).
  int max_features = 8000;
  // OpenCV's contrast threshold (COLMAP's peak threshold x 6): low, for smooth skin.
  double sift_contrast = 0.005;
  double ratio = 0.8;              // Lowe's ratio test
  // Matching again once all views have poses: a looser ratio test, verified by the poses'
  // epipolar geometry. Off by default: it helped the hardest captures measured (noise 0.04 and
  // a 1.5 px blur: 0.61 instead of 0.88 degrees) and slightly hurt easier ones.
  bool guided_matching = false;
  double guided_ratio = 0.9;
  double epipolar_px = 3;          // RANSAC threshold of the fundamental matrix
  int min_pair_inliers = 15;       // a verified image pair
  double max_reprojection_px = 3;  // feature observations beyond are dropped
  // The subject blinks, breathes and moves the mouth between shots; most tracks are two views
  // long, so a point that moves along the epipolar line biases the cameras (0.2-0.25 degrees
  // on 10 realistic views of 3DMM identities, 0.12 without the expression change). A final
  // adjustment gives each shot its own change of the model's expression coefficients (1-sigma
  // prior expression_change, standardised; the first shot is the gauge) and keeps it when
  // it lowers the cost by min_expression_gain; 0 turns it off.
  double expression_change = 0.1;
  double min_expression_gain = 0.12;
  int min_pnp_inliers = 25;        // to register a view without landmarks
  // A round registers by features only the views that see at least this share of the points
  // the best-seen view sees; the rest wait for the points those add (COLMAP's next-best-view
  // order, in batches). All at once (0), a view at the end of 24 realistic views seen by 35 of
  // 50 points came out 38 degrees off and the points it triangulated pulled two neighbours
  // 20-54 degrees away (2 of 5 runs); with 0.5 all 24 were within 0.45 degrees in 4 of 4 runs,
  // registered by 211 of 297 points. 10 realistic views: 0.174 degrees either way.
  double register_share = 0.5;
  int min_pnp_landmarks = 20;      // landmark inliers to initialize a view
  // Views whose landmarks put them turned further than this from frontal (and all but the two
  // least turned) start from their features, from their landmarks only when features cannot
  // place them. Landmark poses of turned views were up to 49 degrees off on 24 realistic
  // views, some while looking frontal, and the points triangulated from them then held them
  // there (all views registered, median 10.6 degrees off); with 20: all within 0.47 degrees,
  // median 0.13 (35: three views 11-29 degrees off). 10 realistic views: 0.17 -> 0.18.
  double landmark_init_max_yaw_deg = 20;
  // Two views placed by their landmarks agree when the relative rotation their verified
  // matches give (essential matrix) is within this of their landmark poses'. A disagreeing
  // view is tried both ways: as placed, and placed by features first. Essential-matrix
  // rotations were 2-16 degrees off on 10 realistic views (20 degrees apart); a view 50 degrees
  // round whose landmarks put it near frontal disagreed by 49-66.
  double landmark_check_max_deg = 20;
  int threads = -1;
  void Check() const;
  void CheckExpression() const;  // expression_change and min_expression_gain only
};

struct FaceSfmSummary {
  std::vector<std::string> from_landmarks;  // initialized from their landmarks
  std::vector<std::string> from_features;   // registered by SIFT points alone
  // Of from_landmarks: turned views that their features could not place (their landmark
  // poses, a degree or more off: the jaw line follows the silhouette).
  std::vector<std::string> landmarks_only;
  std::vector<std::string> unregistered;
  // photo -> why it has no pose: what it lacked (a face, matched points), in one clause.
  std::map<std::string, std::string> why_unregistered;
  int points = 0;
  double landmark_rms_px = 0;  // after the final adjustment
  double feature_rms_px = 0;
  double focal_px = 0;
  // Share of the final cost the shots' changes of expression explained, and whether kept.
  double expression_gain = 0;
  bool expression_kept = false;
  double seconds = 0;
};

// Recovers the cameras of the photos `names` in `images_dir` (all of one size). `calibration`
// holds the intrinsics (kept fixed) or is null (a pinhole from focal_guess, refined). The
// model's frame is the world frame: metres, +Y up, the face looking along +Z. Throws
// facemvs::Error when fewer than two views show a face or nothing can be registered.
// `landmarks`, when given, replaces the detector: the 68 points (pixels) of each view that
// shows a face, by photo name.
SparseModel RecoverCamerasFromFace(const std::string& images_dir,
                                   const std::vector<std::string>& names, const Camera* calibration,
                                   const FaceSfmOptions& options, FaceSfmSummary* summary,
                                   const std::map<std::string, Landmarks2D>* landmarks = nullptr);

}  // namespace facemvs
