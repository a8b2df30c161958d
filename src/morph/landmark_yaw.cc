#include "facemvs/morph/landmark_yaw.h"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>

#include "facemvs/core/error.h"

namespace facemvs {

LandmarkYaw::LandmarkYaw(const MorphableModel& model) {
  if (model.landmarks_ibug68.size() != 68) {
    ThrowError("The face model has no 68-landmark list; give another --model.");
  }
  for (int id = 17; id < 68; ++id) {
    const int v = model.landmarks_ibug68[id];
    Eigen::Vector3f p = model.shape_mean.segment<3>(3 * v);
    if (model.expression_mean.size() == model.shape_mean.size()) {
      p += model.expression_mean.segment<3>(3 * v);
    }
    mean_.emplace_back(p.x(), p.y(), p.z());
    ids_.push_back(id);
  }
}

bool LandmarkYaw::Estimate(const Landmarks2D& points, int width, int height,
                           double* yaw_deg) const {
  std::vector<cv::Point2d> image;
  for (int id : ids_) image.emplace_back(points[id].x(), points[id].y());
  const double f = 1.2 * std::max(width, height);
  const cv::Matx33d k(f, 0, 0.5 * width, 0, f, 0.5 * height, 0, 0, 1);
  cv::Mat rvec, tvec;
  if (!cv::solvePnP(mean_, image, k, cv::noArray(), rvec, tvec, false, cv::SOLVEPNP_EPNP)) {
    return false;
  }
  cv::solvePnP(mean_, image, k, cv::noArray(), rvec, tvec, true, cv::SOLVEPNP_ITERATIVE);
  cv::Mat r;
  cv::Rodrigues(rvec, r);
  const cv::Mat center = -r.t() * tvec;  // the camera in model coordinates (+Z out of the face)
  if (center.at<double>(2) <= 0) return false;
  *yaw_deg = std::atan2(center.at<double>(0), center.at<double>(2)) * 180 / M_PI;
  return true;
}

}  // namespace facemvs
