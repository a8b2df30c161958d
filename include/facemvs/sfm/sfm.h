// Structure from motion with the COLMAP 3.8 command line (Schoenberger & Frahm,
// "Structure-from-Motion Revisited", CVPR 2016): SIFT features on the CPU, matching, the
// incremental mapper, and the largest model converted to text in WORKSPACE/sparse.
#pragma once

#include <map>
#include <opencv2/core/mat.hpp>
#include <string>
#include <vector>

#include "facemvs/core/camera.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/sfm/face_sfm.h"
#include "facemvs/sfm/intake.h"
#include "facemvs/sfm/pair_selection.h"

namespace facemvs {

struct SfmOptions {
  std::string images_dir;
  std::string workspace;
  // A calibration (camera.json); its intrinsics are held fixed. Empty: COLMAP estimates one
  // SIMPLE_RADIAL camera shared by all images.
  std::string camera_json;
  // exhaustive (every pair), sequential (neighbours in name order, as a video's frames),
  // pairs (those a look at small copies selects, see pair_selection.h), or auto: exhaustive up
  // to exhaustive_max_photos photos, pairs beyond. 24 realistic photos of a 3DMM identity:
  // 138 of 276 pairs, COLMAP's matching 4.6 -> 2.2 min, the stage 425 -> 274 s, every view
  // within 0.06 degrees (0.09 exhaustive); the 61 Buddha photos: 349 of 1,830 pairs.
  std::string matcher = "auto";
  int exhaustive_max_photos = 20;
  PairSelectionOptions pair_selection;
  // With sequential: each photo (in name order, as a video's frames) is matched with this many
  // next ones, and with those 2, 4, 8... further when quadratic.
  int sequential_overlap = 10;
  bool sequential_quadratic = true;
  std::string mask_dir;                // 8-bit masks (NAME.png): features only where non-zero
  int max_image_size = 1600;           // longer side; larger photos are resized (intrinsics too)
  // COLMAP's default SIFT peak threshold (0.0067) finds 60-100 features on smooth skin at
  // 800x600; 0.001 finds about 1,000.
  double sift_peak_threshold = 0.001;
  // Features kept per photo (the largest scales first; COLMAP's default). It matches them all
  // against all on the CPU: 10 photos of 1600 px in a cluttered room made 9,500 each and took
  // 30 s; 4,096 took 17 s with the same cameras.
  int max_features = 8192;
  // Mapper initialization: COLMAP's defaults (100 inliers, 16 degrees) reject the sparse
  // matches faces give.
  int init_min_num_inliers = 50;
  double init_min_tri_angle_deg = 8;
  // Plausible focal lengths over the photo's longer side (0.3-6: 11-216 mm for 35 mm film);
  // the mapper drops views whose camera leaves the range and registers them again. With
  // COLMAP's 0.1-10, 10 views of two sizes (480x360, 384x288) collapsed the smaller camera to
  // 0.21 and put views up to 38 degrees off with all registered; with 0.3-6, 0.03.
  double min_focal_ratio = 0.3;
  double max_focal_ratio = 6;
  // A view COLMAP puts this many times further from the others' median centre than they are
  // is dropped (DropFarOffViews); a walk along a line reaches about 2.
  double max_center_spread = 20;
  // COLMAP's features: "sift", "affine" (affine-adapted regions with domain-size pooled
  // descriptors, Dong & Soatto, "Domain-Size Pooling in Local Descriptors: DSP-SIFT", CVPR
  // 2015, matched again under each pair's two-view geometry), or "auto": SIFT, then affine
  // when SIFT leaves photos unregistered; affine at once where the faces put neighbouring
  // photos further apart than face_first_min_step_deg. Affine features survive 20-degree
  // steps round a face (10 realistic renders 18 degrees apart: none registered with SIFT,
  // all with them, rotation median 0.15 degrees) but locate less precisely on close views
  // (24 views of the scan: 0.14 degrees against 0.05) and cost three times as long.
  std::string features = "auto";
  double affine_peak_threshold = 0.002;
  // Whether COLMAP's mapper triangulates points only two photos see ("keep", "ignore", or
  // "auto": kept with affine features or where the faces put neighbouring photos further
  // apart than face_first_min_step_deg). COLMAP ignores them, but 20 degrees apart most points
  // are seen twice: 10 realistic photos of the scan, the same matches, 2,772 -> 11,640 points,
  // focal length 2.8 -> 1.8 % short and rotation median 0.38 -> 0.11 degrees; at 24 views the
  // same cameras with the mapper 1.5x as long.
  std::string two_view_tracks = "auto";
  // Gaussian blur (pixels) of the copies SIFT sees; the photos themselves stay as they are.
  // -1: automatic, 1 px when the estimated noise exceeds feature_noise_threshold (a blur of
  // 1 px on 2/255 noise cut the scan capture's rotation error from 0.34 to 0.10 degrees).
  double feature_blur_px = -1;
  double feature_noise_threshold = 0.8 / 255;
  int num_threads = -1;
  std::string colmap = "colmap";
  // Camera recovery: "colmap"; "landmarks" (face-aware recovery, COLMAP not run); "auto":
  // COLMAP, then face-aware recovery when COLMAP fails or registers fewer than all photos
  // and face.model_path is set (its result is kept when it registers more photos).
  std::string init = "auto";
  FaceSfmOptions face;
  // Duplicates, blurred photos and photos stored turned (the turn is looked for with a face
  // model only: it needs a face).
  PhotoScreenOptions screen;
  // The face-aware recovery's poses replace a partial COLMAP model only when every view both
  // hold agrees to this many degrees: landmark poses of strongly turned views can be 10-60
  // degrees off while still registering (24 realistic views, the last seven), and COLMAP's
  // poses of the others are then lost for more views of worse ones. COLMAP's second run with
  // affine features replaces the first model only within this of it, or of the face's poses.
  double max_view_disagreement_deg = 2;
  // Without a calibration, the focal length the photos' Exif records (one 35 mm equivalent
  // for all) starts COLMAP (as a prior it refines, so image pairs are verified with the
  // essential matrix) and the face-aware recovery (instead of face.focal_guess).
  bool use_exif_focal = true;
  // In "auto": where the faces' landmarks put neighbouring photos further apart than this
  // (median, degrees), the face-aware recovery runs first and COLMAP only when it leaves
  // photos unregistered. COLMAP's incremental mapper needs views every 10-15 degrees: at 20
  // it registered none of 10 real hand-held photos of a face nor of 10 realistic renders, and
  // spent 90 s finding so. 0: COLMAP always first.
  double face_first_min_step_deg = 12;
  // Where the face-aware recovery runs first (above) and registers at least half the photos,
  // some by their features, COLMAP's runs take its focal length and hold it fixed (sfm.cc).
  bool face_focal_when_wide = true;
  void Check() const;
};

struct SfmSummary {
  int images = 0;
  std::string features;  // what COLMAP's kept model was made with: sift or affine
  int registered = 0;
  std::vector<std::string> unregistered;
  // photo -> why it has no pose (one clause; what to do is in the warning)
  std::map<std::string, std::string> why_unregistered;
  std::map<std::string, std::string> left_out;  // photo -> why it was not used (one sentence)
  // Photos that are a registered photo again at the same size (PhotoScreen::duplicate_of):
  // photo -> that photo, whose camera it takes. They stay out of the model, to which they add
  // nothing, and are listed in WS/duplicates.json (kDuplicatesFile), which `export` reads.
  std::map<std::string, std::string> duplicates;
  std::map<std::string, int> turned_deg;        // photo -> clockwise turn applied to its copy
  // photo -> why COLMAP's pose of it was dropped (a centre far off all the others')
  std::map<std::string, std::string> misplaced;
  int models = 0;
  std::string matcher;    // what COLMAP's kept model was matched with (auto resolved)
  // Photo pairs matched in full, of images (images - 1) / 2 (0: not counted, sequential).
  int pairs_matched = 0;
  int points = 0;
  double mean_reprojection_error_px = 0;
  double mean_track_length = 0;
  double estimated_noise = 0;  // median over images, [0, 1] units
  double feature_blur_px = 0;  // what was applied
  // "colmap" or "landmarks" (the face-aware recovery), and where each registered photo's
  // pose came from: colmap, landmarks or features.
  std::string method = "colmap";
  int colmap_registered = 0;
  std::string colmap_failure;  // COLMAP's error when it registered nothing
  // Why the face-aware recovery's poses were not kept although they registered more photos
  // ("" when they were, or were not needed).
  std::string face_rejected;
  // The median step between neighbouring photos by their faces' landmarks (0: not measured),
  // and why COLMAP was not run ("" when it was).
  double face_step_deg = 0;
  bool two_view_tracks = false;  // the kept COLMAP run's mapper triangulated them
  bool focal_from_face = false;  // COLMAP ran with the face-aware recovery's focal, fixed
  std::string colmap_skipped;
  std::map<std::string, std::string> source;
  // The photos' Exif focal length used as the start (0: none; a note says why, e.g. "2 of
  // 10 photos record none").
  double exif_focal_35mm = 0;
  std::string exif_note;
  FaceSfmSummary face;
  double seconds = 0;
};

// Noise standard deviation of an image in [0, 1] units (Immerkaer, "Fast Noise Variance
// Estimation", CVIU 1996), on the grey image.
double EstimateImageNoise(const cv::Mat& image);

SfmSummary RunSfm(const SfmOptions& options);

// Drops the views whose camera centre lies more than `max_spread` times the median distance
// of the centres from their median away from it, and returns their names and why. COLMAP can
// register a view with the right orientation 850 times the capture's size away (from points
// near infinity); one such view also turns an alignment of the centres over.
std::map<std::string, std::string> DropFarOffViews(double max_spread, SparseModel* model);

// The COLMAP matcher options.matcher comes to for these photo names: auto is exhaustive up to
// exhaustive_max_photos and pairs beyond; pairs is exhaustive (with a warning) when a name
// holds a space, at which COLMAP's match list splits its lines.
std::string ResolveMatcher(const SfmOptions& options, const std::vector<std::string>& names);

// How far two reconstructions of the same photos disagree: the largest angle between a view's
// orientations in the two, once the frames are rotated onto each other (by the rotation that
// the most views agree with), and that view.
struct ViewDisagreement {
  double deg = 0;
  std::string view;
  int common = 0;  // views both hold; fewer than 2: nothing to compare, deg 0
};
ViewDisagreement WorstViewRotationDisagreement(const SparseModel& a, const SparseModel& b);
// Each shared view's angle (degrees, by name) under that same alignment; empty when the models
// share fewer than two views.
std::map<std::string, double> ViewRotationDisagreementsDeg(const SparseModel& a,
                                                           const SparseModel& b);

// The photos that are another photo again and take its camera (SfmSummary::duplicates), in
// WS/kDuplicatesFile as {"duplicates": {photo: its twin}}; read as empty when absent.
inline constexpr const char* kDuplicatesFile = "duplicates.json";
std::map<std::string, std::string> ReadDuplicates(const std::string& workspace);
// Written atomically; removed when there are none (a stale list from an earlier run).
void WriteDuplicates(const std::map<std::string, std::string>& duplicates,
                     const std::string& workspace);
// Adds each duplicate whose twin `model` holds, with the twin's camera and pose and no
// observations; returns how many.
int AddDuplicates(const std::map<std::string, std::string>& duplicates, SparseModel* model);

// Lists the photos of a folder (sorted by name): .jpg .jpeg .png .tif .tiff .bmp.
std::vector<std::string> ListImages(const std::string& dir);

}  // namespace facemvs
