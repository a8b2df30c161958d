#include "facemvs/eval/camera_metrics.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "facemvs/core/statistics.h"
#include "facemvs/eval/geometry_metrics.h"

namespace facemvs {
nlohmann::json CameraErrors::ToJson() const {
  return {{"matched", matched},
          {"scale", scale},
          {"rotation_median_deg", rotation_median_deg},
          {"rotation_max_deg", rotation_max_deg},
          {"center_median_mm", 1000 * center_median_m},
          {"center_max_mm", 1000 * center_max_m},
          {"relative_rotation_median_deg", relative_rotation_median_deg},
          {"rotation_median_deg_axes_aligned", rotation_median_deg_axes_aligned}};
}

CameraErrors CompareCameras(const SparseModel& estimated, const SparseModel& truth) {
  const Sim3d sim = AlignCameraCenters(estimated, truth);
  std::map<std::string, const Image*> by_name;
  for (const auto& [id, image] : truth.images) by_name[image.name] = &image;
  CameraErrors e;
  e.scale = sim.scale;
  std::vector<double> rotations, centers;
  for (const auto& [id, image] : estimated.images) {
    auto it = by_name.find(image.name);
    if (it == by_name.end()) continue;
    // cam_from_true_world = cam_from_est_world * est_world_from_true_world.
    const Eigen::Quaterniond aligned = image.cam_from_world.rotation * sim.rotation.inverse();
    rotations.push_back(aligned.angularDistance(it->second->cam_from_world.rotation) * 180 / M_PI);
    centers.push_back((sim * image.ProjectionCenter() - it->second->ProjectionCenter()).norm());
  }
  e.matched = static_cast<int>(rotations.size());

  std::vector<std::pair<const Image*, const Image*>> pairs;
  for (const auto& [id, image] : estimated.images) {
    auto it = by_name.find(image.name);
    if (it != by_name.end()) pairs.emplace_back(&image, it->second);
  }
  std::vector<double> relative;
  for (size_t i = 0; i < pairs.size(); ++i) {
    for (size_t j = i + 1; j < pairs.size(); ++j) {
      const Eigen::Quaterniond est =
          pairs[i].first->cam_from_world.rotation * pairs[j].first->cam_from_world.rotation.inverse();
      const Eigen::Quaterniond tru = pairs[i].second->cam_from_world.rotation *
                                     pairs[j].second->cam_from_world.rotation.inverse();
      relative.push_back(est.angularDistance(tru) * 180 / M_PI);
    }
  }
  e.relative_rotation_median_deg = Median(relative);

  // Centres plus points one arm's length along each camera's x, y and z axes.
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : pairs) mean += p.first->ProjectionCenter();
  mean /= static_cast<double>(pairs.size());
  double spread = 0;
  for (const auto& p : pairs) spread += (p.first->ProjectionCenter() - mean).squaredNorm();
  const double arm_est = 0.5 * std::sqrt(spread / pairs.size()), arm_true = arm_est * sim.scale;
  Eigen::Matrix3Xd src(3, 4 * pairs.size()), dst(3, 4 * pairs.size());
  for (size_t i = 0; i < pairs.size(); ++i) {
    const Image& a = *pairs[i].first;
    const Image& b = *pairs[i].second;
    src.col(4 * i) = a.ProjectionCenter();
    dst.col(4 * i) = b.ProjectionCenter();
    const Eigen::Matrix3d ra = a.cam_from_world.rotation.inverse().toRotationMatrix();
    const Eigen::Matrix3d rb = b.cam_from_world.rotation.inverse().toRotationMatrix();
    for (int k = 0; k < 3; ++k) {
      src.col(4 * i + 1 + k) = a.ProjectionCenter() + arm_est * ra.col(k);
      dst.col(4 * i + 1 + k) = b.ProjectionCenter() + arm_true * rb.col(k);
    }
  }
  const Sim3d axes = Sim3d::Estimate(src, dst);
  std::vector<double> axes_rotations;
  for (const auto& p : pairs) {
    const Eigen::Quaterniond aligned = p.first->cam_from_world.rotation * axes.rotation.inverse();
    axes_rotations.push_back(aligned.angularDistance(p.second->cam_from_world.rotation) * 180 / M_PI);
  }
  e.rotation_median_deg_axes_aligned = Median(axes_rotations);
  e.rotation_median_deg = Median(rotations);
  e.center_median_m = Median(centers);
  e.rotation_max_deg = rotations.empty() ? 0 : *std::max_element(rotations.begin(), rotations.end());
  e.center_max_m = centers.empty() ? 0 : *std::max_element(centers.begin(), centers.end());
  return e;
}

}  // namespace facemvs
