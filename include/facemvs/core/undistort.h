// Photos resampled into pinhole cameras: distortion removed and, optionally, a smaller size.
#pragma once

#include <opencv2/core/mat.hpp>

#include "facemvs/core/camera.h"

namespace facemvs {

// The pinhole camera a photo of `camera` is resampled into: no distortion, the longer side
// at most max_size pixels (0: the camera's own size).
Camera UndistortedCamera(const Camera& camera, int max_size);

// Resamples `photo` (taken with `camera`) into `pinhole`; shrinking pre-blurs against aliasing.
cv::Mat UndistortPhoto(const cv::Mat& photo, const Camera& camera, const Camera& pinhole);

}  // namespace facemvs
