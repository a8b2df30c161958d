// Fixed cameras checked against a new capture's own landmarks: each view's detected landmarks
// against where the other views' cameras triangulate them (leave one out). A rig camera that
// was knocked or turned since the rig was calibrated stands out by tens of pixels.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "facemvs/core/landmarks_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/face/landmarks.h"

namespace facemvs {

struct LandmarkCameraCheckOptions {
  // A camera moved when its landmarks lie further from where the others put them (median
  // over landmarks 17-67) than a turn of this many degrees shifts them: 38 px at a focal
  // length of 2200 px, where dlib's points drift 3-6 px in frontal views and up to about 25 px
  // in oblique ones with an open jaw.
  double max_turn_deg = 1.0;
  // Only views that see the face within this yaw are checked: the detector's points drift in
  // oblique views.
  double max_yaw_deg = 45;
  int min_landmarks = 20;
  TriangulationOptions triangulation;
  void Check() const;
};

struct LandmarkCameraCheck {
  std::string name;
  int landmarks = 0;     // landmarks compared (0: not checked)
  double median_px = 0;  // median distance to their leave-one-out projection
  double threshold_px = 0;
  bool moved = false;
};

// One entry per view of `per_image` (views the check cannot judge have landmarks = 0).
std::vector<LandmarkCameraCheck> CheckCamerasWithLandmarks(
    const SparseModel& model, const std::map<int, Landmarks2D>& per_image,
    const LandmarkCameraCheckOptions& options);

}  // namespace facemvs
