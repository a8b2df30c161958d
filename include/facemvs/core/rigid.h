// Rigid and similarity transforms, named by what they map: cam_from_world maps a
// point_in_world to a point_in_cam.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace facemvs {

struct Rigid3d {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Rigid3d() = default;
  Rigid3d(const Eigen::Quaterniond& r, const Eigen::Vector3d& t) : rotation(r), translation(t) {}

  Eigen::Vector3d operator*(const Eigen::Vector3d& point) const {
    return rotation * point + translation;
  }
  Rigid3d operator*(const Rigid3d& other) const {
    return {rotation * other.rotation, rotation * other.translation + translation};
  }
  Rigid3d Inverse() const {
    const Eigen::Quaterniond inv = rotation.inverse();
    return {inv, -(inv * translation)};
  }
  Eigen::Matrix<double, 3, 4> ToMatrix() const {
    Eigen::Matrix<double, 3, 4> m;
    m.leftCols<3>() = rotation.toRotationMatrix();
    m.col(3) = translation;
    return m;
  }
};

// point_out = scale * R * point_in + t.
struct Sim3d {
  double scale = 1;
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Eigen::Vector3d operator*(const Eigen::Vector3d& point) const {
    return scale * (rotation * point) + translation;
  }
  Sim3d Inverse() const {
    Sim3d inv;
    inv.scale = 1 / scale;
    inv.rotation = rotation.conjugate();
    inv.translation = -(inv.rotation * translation) * inv.scale;
    return inv;
  }
  // Umeyama's least-squares similarity mapping `src` onto `dst` (columns are points);
  // needs at least 3 non-collinear points.
  static Sim3d Estimate(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst);
};

// Linear (DLT) triangulation of a point seen by two cameras, from undistorted normalized image
// coordinates (Hartley & Zisserman, "Multiple View Geometry", 12.2); false when degenerate or
// behind either camera.
bool TriangulatePoint(const Rigid3d& cam1_from_world, const Eigen::Vector2d& normalized1,
                      const Rigid3d& cam2_from_world, const Eigen::Vector2d& normalized2,
                      Eigen::Vector3d* point_in_world);

// The camera looking from `center` at `target` with image up along `up` (y points down in
// the image, z forward).
Rigid3d LookAt(const Eigen::Vector3d& center, const Eigen::Vector3d& target,
               const Eigen::Vector3d& up);

}  // namespace facemvs
