// 68 face landmarks per view with dlib (HOG face detector, Dalal & Triggs 2005; ensemble of
// regression trees, Kazemi & Sullivan, "One Millisecond Face Alignment", CVPR 2014), and
// their triangulation over views.
#pragma once

#include <Eigen/Core>
#include <array>
#include <map>
#include <memory>
#include <opencv2/core/mat.hpp>
#include <string>
#include <vector>

#include "facemvs/core/landmarks_io.h"
#include "facemvs/core/sparse_model.h"

namespace facemvs {


struct FaceDetection {
  cv::Rect box;
  Landmarks2D points;  // COLMAP pixel convention (centre of the top-left pixel at 0.5, 0.5)
};

struct LandmarkDetectorOptions {
  std::string predictor_path = "/usr/share/dlib/shape_predictor_68_face_landmarks.dat";
  // Pyramid up-sampling steps when no face is found at the original size, for photos whose
  // shorter side is below upsample_below_px. In a larger photo a face under the detector's 80 px
  // (a ninth of the short side) is a bystander or a poster, not the subject; up-sampling a
  // large photo costs seconds, paid by every photo of an object, which has no face to find.
  int max_upsample = 1;
  int upsample_below_px = 720;
  // Faces are searched on a copy whose longer side is at most this, then found again at full
  // size in a crop around each (the shape predictor is sensitive to the box); landmarks are
  // fitted at full size.
  int detect_max_side_px = 1600;
  // Test-time averaging of the shape predictor: the image mirrored (landmark ids swapped
  // left-right) and the box shifted and scaled by this fraction; the 68 points are the mean
  // over all fits. The regression trees' errors depend on the box and on the side, so the mean
  // is steadier than one fit. 0 turns it off.
  double box_jitter = 0.04;
  bool mirror = true;
  void Check() const;
};

class LandmarkDetector {
 public:
  explicit LandmarkDetector(const LandmarkDetectorOptions& options = LandmarkDetectorOptions());
  ~LandmarkDetector();
  // Every face found, largest first.
  std::vector<FaceDetection> Detect(const cv::Mat& bgr) const;
  // The 68 points fitted inside a given face box (the detector's kind of box).
  Landmarks2D Fit(const cv::Mat& bgr, const cv::Rect& box) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The five points of the term project: left eye centre, right eye centre (as seen in the
// image), nose tip, left and right mouth corner.
std::array<Eigen::Vector2d, 5> FivePoints(const Landmarks2D& points);


struct TriangulationOptions {
  double inlier_px = 6.0;             // RANSAC and final inlier threshold (at 800x600)
  double max_yaw_deg = 45.0;          // views seeing the face more obliquely are left out
  double contour_max_yaw_deg = 25.0;  // jaw-line points 0-16 are dropped from views beyond
  int min_views = 2;
  void Check() const;
};

// Triangulates each landmark id over the views that detected it: RANSAC over view pairs,
// then Ceres refinement of the 3D point with a robust loss over its inlier views.
std::vector<Landmark3D> TriangulateLandmarks(const SparseModel& model,
                                             const std::map<int, Landmarks2D>& per_image,
                                             const TriangulationOptions& options);

// The face's centre (between eyes and mouth) and direction (out of the face, the side the
// nose points to) from 3D landmarks 30, 36, 45, 48 and 54; false when any is missing.
bool FaceFrame(const std::map<int, Eigen::Vector3d>& landmarks, Eigen::Vector3d* center,
               Eigen::Vector3d* forward);


}  // namespace facemvs
