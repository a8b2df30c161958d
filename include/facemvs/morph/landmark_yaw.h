// Where a camera stands around a face, from the face's 68 detected landmarks alone: PnP
// (EPnP, then refined) against a morphable model's mean landmarks 17-67 (the jaw line follows
// the silhouette as the head turns) with a pinhole of focal 1.2x the longer side. A first
// look, a few degrees near frontal and reading short past about 45 degrees.
#pragma once

#include <opencv2/core/types.hpp>
#include <vector>

#include "facemvs/core/landmarks_io.h"
#include "facemvs/morph/morphable_model.h"

namespace facemvs {

class LandmarkYaw {
 public:
  // Throws facemvs::Error when the model has no 68-landmark list.
  explicit LandmarkYaw(const MorphableModel& model);
  // The camera's azimuth around the face (0: frontal, positive: from the face's left, i.e. the
  // camera towards +X of the model), or false when no pose is found.
  bool Estimate(const Landmarks2D& points, int width, int height, double* yaw_deg) const;

 private:
  std::vector<cv::Point3d> mean_;
  std::vector<int> ids_;
};

}  // namespace facemvs
