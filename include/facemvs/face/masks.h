// Skin and face masks. The skin model is the term project's (../shared/seeds/000): two
// 4-component Gaussian mixtures over BT.601 YCbCr (0-255) for skin and non-skin, Bayes
// posterior with P(skin) = 0.8 (after Jones & Rehg, "Statistical Color Models with
// Application to Skin Detection", IJCV 2002).
#pragma once

#include <opencv2/core/mat.hpp>
#include <vector>

#include "facemvs/face/landmarks.h"

namespace facemvs {

// P(skin | colour) per pixel, CV_32F in [0, 1], for an 8-bit BGR image (from a table at 7
// bits per channel).
cv::Mat SkinPosterior(const cv::Mat& bgr);
// The posterior of one colour (0-255 per channel), computed directly.
float ExactSkinPosterior(float b, float g, float r);

struct FaceMaskOptions {
  double skin_threshold = 0.5;
  // The landmark hull is extended above the brows by this fraction of the nose-bridge-to-chin
  // distance (the forehead), and dilated by this fraction of the face width.
  double forehead_fraction = 0.2;
  double dilate_fraction = 0.02;
  // Below this fraction of skin inside the hull the colour model is not trusted (lighting,
  // make-up) and the hull alone is the mask.
  double min_skin_fraction = 0.3;
  void Check() const;
};

// Skin posterior above the threshold, inside the landmarks' extended hull, cleaned up (holes
// of eyes, brows and lips filled, the largest region kept). 8-bit, 255 = face. Extra points
// (pixels) widen the hull: the projection of the face's 3D extent where it is known.
cv::Mat FaceMask(const cv::Mat& bgr, const Landmarks2D& landmarks, const FaceMaskOptions& options,
                 const std::vector<Eigen::Vector2d>& extra_hull_points = {});

// The same skin test and clean-up inside a given face region (8-bit, 255 = face), e.g. a
// morphable model's face region rendered into the view. `face_width_px` scales the clean-up.
cv::Mat FaceMaskInRegion(const cv::Mat& bgr, const cv::Mat& region, double face_width_px,
                         const FaceMaskOptions& options);

// The subject of a photo that shows no face (an object on a table), for held-out
// evaluation, from the subject's sparse 3D points projected into the photo: their densest
// region (the subject's surface holds most of them; the table and room around it a few,
// scattered), its outline drawn by the points themselves (each a disc of a few point
// spacings, closed), then GrabCut (Rother et al., "GrabCut", SIGGRAPH 2004) in a band
// around it.
struct SubjectMaskOptions {
  int max_size = 1024;            // GrabCut runs on a copy with at most this longer side
  int iterations = 5;
  double density_cell = 1.0 / 170;  // density grid cell, as a fraction of the longer side
  // Dense: above this fraction of the 95th percentile. A side seen at a grazing angle holds a
  // quarter of the points of a frontal one (the Buddha's neck: 0.24); at 0.25 it fell out.
  double density_fraction = 0.1;
  double splat_spacings = 1.5;      // each point grows to a disc of this many point spacings
  double close_spacings = 2.5;      // gaps between the discs up to twice this are closed
  double band = 0.04;             // the outline is free within this fraction of the region's size
  void Check() const;
};
// 8-bit, 255 = subject; empty when fewer than 3 points fall inside the photo.
cv::Mat SubjectMask(const cv::Mat& bgr, const std::vector<Eigen::Vector2d>& subject_pixels,
                    const SubjectMaskOptions& options);

}  // namespace facemvs
