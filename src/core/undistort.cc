#include "facemvs/core/undistort.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/camera_json.h"
#include "facemvs/core/error.h"

namespace facemvs {

Camera UndistortedCamera(const Camera& camera, int max_size) {
  Camera pinhole = ShrinkCamera(camera.Undistorted(), max_size);
  pinhole.camera_id = camera.camera_id;
  return pinhole;
}

std::map<int, double> FocalScales(const SparseModel& sparse, const SparseModel& dense) {
  std::map<int, double> out;
  for (const auto& [id, refined] : dense.cameras) {
    const auto original = sparse.cameras.find(id);
    if (original == sparse.cameras.end()) continue;
    const Camera expected =
        UndistortedCamera(original->second, std::max(refined.width, refined.height));
    if (expected.width != refined.width || expected.height != refined.height) continue;
    const double scale = refined.GetIntrinsics().fx / expected.GetIntrinsics().fx;
    if (std::abs(scale - 1) > 1e-9) out[id] = scale;
  }
  return out;
}

cv::Mat UndistortPhoto(const cv::Mat& photo, const Camera& camera, const Camera& pinhole) {
  FACEMVS_CHECK(photo.cols == camera.width && photo.rows == camera.height);
  const bool same = !camera.HasDistortion() && pinhole.width == camera.width &&
                    pinhole.height == camera.height &&
                    (pinhole.CalibrationMatrix() - camera.CalibrationMatrix()).norm() < 1e-9;
  if (same) return photo;
  cv::Mat mx(pinhole.height, pinhole.width, CV_32F), my(pinhole.height, pinhole.width, CV_32F);
  for (int y = 0; y < pinhole.height; ++y) {
    for (int x = 0; x < pinhole.width; ++x) {
      const Eigen::Vector2d p = camera.ImgFromCam(pinhole.CamFromImg({x + 0.5, y + 0.5}));
      mx.at<float>(y, x) = static_cast<float>(p.x() - 0.5);
      my.at<float>(y, x) = static_cast<float>(p.y() - 0.5);
    }
  }
  // remap has no area filter: blur first when shrinking.
  cv::Mat source = photo;
  const double shrink = static_cast<double>(camera.width) / pinhole.width;
  if (shrink > 1.2) cv::GaussianBlur(photo, source, cv::Size(0, 0), 0.5 * shrink);
  cv::Mat out;
  cv::remap(source, out, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  return out;
}

}  // namespace facemvs
