// Photos resampled into pinhole cameras: distortion removed and, optionally, a smaller size.
#pragma once

#include <opencv2/core/mat.hpp>

#include <map>

#include "facemvs/core/camera.h"
#include "facemvs/core/sparse_model.h"

namespace facemvs {

// The pinhole camera a photo of `camera` is resampled into: no distortion, the longer side
// at most max_size pixels (0: the camera's own size).
Camera UndistortedCamera(const Camera& camera, int max_size);

// The focal-length scale of each camera of `dense` (the depth stage's pinhole copies,
// WS/dense/sparse, whose focal lengths its photometric refinement may correct) against the
// same camera of `sparse` resampled to dense's size; cameras that agree are left out.
std::map<int, double> FocalScales(const SparseModel& sparse, const SparseModel& dense);

// Resamples `photo` (taken with `camera`) into `pinhole`; shrinking pre-blurs against aliasing.
cv::Mat UndistortPhoto(const cv::Mat& photo, const Camera& camera, const Camera& pinhole);

}  // namespace facemvs
