#include "facemvs/core/rigid.h"

#include <Eigen/Dense>
#include <Eigen/Geometry>

#include "facemvs/core/error.h"

namespace facemvs {

bool TriangulatePoint(const Rigid3d& cam1_from_world, const Eigen::Vector2d& normalized1,
                      const Rigid3d& cam2_from_world, const Eigen::Vector2d& normalized2,
                      Eigen::Vector3d* point_in_world) {
  Eigen::Matrix4d A;
  const auto rows = [&A](const Rigid3d& cam_from_world, const Eigen::Vector2d& n, int row) {
    const Eigen::Matrix<double, 3, 4> p = cam_from_world.ToMatrix();
    A.row(row) = n.x() * p.row(2) - p.row(0);
    A.row(row + 1) = n.y() * p.row(2) - p.row(1);
  };
  rows(cam1_from_world, normalized1, 0);
  rows(cam2_from_world, normalized2, 2);
  const Eigen::JacobiSVD<Eigen::Matrix4d> svd(A, Eigen::ComputeFullV);
  const Eigen::Vector4d x = svd.matrixV().col(3);
  if (std::abs(x[3]) < 1e-12) return false;
  *point_in_world = x.head<3>() / x[3];
  return (cam1_from_world * *point_in_world).z() > 0 && (cam2_from_world * *point_in_world).z() > 0;
}

Sim3d Sim3d::Estimate(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst) {
  if (src.cols() < 3 || src.cols() != dst.cols()) {
    ThrowError("A similarity needs at least 3 matching points (got ", src.cols(), " and ",
               dst.cols(), ").");
  }
  const Eigen::Matrix4d m = Eigen::umeyama(src, dst, /*with_scaling=*/true);
  Sim3d sim;
  const Eigen::Matrix3d sr = m.topLeftCorner<3, 3>();
  sim.scale = std::cbrt(sr.determinant());
  if (!(sim.scale > 0)) ThrowError("The points are degenerate; no similarity can be estimated.");
  sim.rotation = Eigen::Quaterniond(sr / sim.scale).normalized();
  sim.translation = m.topRightCorner<3, 1>();
  return sim;
}

Rigid3d LookAt(const Eigen::Vector3d& center, const Eigen::Vector3d& target,
               const Eigen::Vector3d& up) {
  const Eigen::Vector3d z = (target - center).normalized();
  Eigen::Vector3d x = z.cross(up);
  if (x.norm() < 1e-9) x = z.unitOrthogonal();
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);  // points down in the image
  Eigen::Matrix3d r;
  r.row(0) = x;
  r.row(1) = y;
  r.row(2) = z;
  Rigid3d cam_from_world;
  cam_from_world.rotation = Eigen::Quaterniond(r).normalized();
  cam_from_world.translation = -(r * center);
  return cam_from_world;
}

}  // namespace facemvs
