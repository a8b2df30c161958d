// Reprojection costs of the face-aware camera recovery (private header, shared with its test).
#pragma once

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Core>
#include <memory>

namespace facemvs::sfm_internal {

// Expression modes of the model the recovery refines (a compile-time size for autodiff; a
// model with fewer modes pads with zero columns, whose coefficients the priors keep at zero).
constexpr int kExpression = 20;

struct Pinhole {
  double fx, fy, cx, cy;
  Eigen::Vector2d Project(const Eigen::Vector3d& p, double focal_scale) const {
    return {focal_scale * fx * p.x() / p.z() + cx, focal_scale * fy * p.y() / p.z() + cy};
  }
};

// Reprojection in undistorted pixels, divided by the observation's noise. Parameters: pose
// (angle-axis, translation: cam_from_world), point_in_world, focal-length scale.
struct ReprojectionCost {
  ReprojectionCost(const Pinhole& k, const Eigen::Vector2d& uv, double sigma)
      : k(k), uv(uv), sigma(sigma) {}
  template <typename T>
  bool operator()(const T* pose, const T* point, const T* focal_scale, T* r) const {
    T p[3];
    ceres::AngleAxisRotatePoint(pose, point, p);
    p[0] += pose[3], p[1] += pose[4], p[2] += pose[5];
    if (p[2] < T(1e-6)) p[2] = T(1e-6);
    r[0] = (focal_scale[0] * T(k.fx) * p[0] / p[2] + T(k.cx) - T(uv.x())) / T(sigma);
    r[1] = (focal_scale[0] * T(k.fy) * p[1] / p[2] + T(k.cy) - T(uv.y())) / T(sigma);
    return true;
  }
  static ceres::CostFunction* Create(const Pinhole& k, const Eigen::Vector2d& uv, double sigma) {
    return new ceres::AutoDiffCostFunction<ReprojectionCost, 2, 6, 3, 1>(
        new ReprojectionCost(k, uv, sigma));
  }
  Pinhole k;
  Eigen::Vector2d uv;
  double sigma;
};

// ReprojectionCost of a point on the face that this shot's change of expression `delta` (a
// fourth parameter: standardised coefficients of the model's first kExpression modes) moves by
// `basis` * delta. The subject blinks, breathes and moves the mouth between shots; a two-view
// track alone cannot tell that from a camera error, the shot's landmarks and all its face
// points together can. The deformation is linear, so its Jacobian is the point's (automatic)
// times the basis: a 30-parameter autodiff per observation made the recovery twice as slow.
class DeformedReprojectionCost : public ceres::SizedCostFunction<2, 6, 3, 1, kExpression> {
 public:
  using Basis = Eigen::Matrix<double, 3, kExpression>;
  DeformedReprojectionCost(const Pinhole& k, const Eigen::Vector2d& uv, double sigma,
                           const Basis& basis)
      : rigid_(ReprojectionCost::Create(k, uv, sigma)), basis_(basis) {}
  static ceres::CostFunction* Create(const Pinhole& k, const Eigen::Vector2d& uv, double sigma,
                                     const Basis& basis) {
    return new DeformedReprojectionCost(k, uv, sigma, basis);
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    using RowMajor23 = Eigen::Matrix<double, 2, 3, Eigen::RowMajor>;
    const Eigen::Map<const Eigen::Matrix<double, kExpression, 1>> delta(parameters[3]);
    const Eigen::Vector3d moved = Eigen::Map<const Eigen::Vector3d>(parameters[1]) + basis_ * delta;
    const double* inner[3] = {parameters[0], moved.data(), parameters[2]};
    if (!jacobians) return rigid_->Evaluate(inner, residuals, nullptr);
    RowMajor23 d_point;
    double* inner_jacobians[3] = {jacobians[0], d_point.data(), jacobians[2]};
    if (!rigid_->Evaluate(inner, residuals, inner_jacobians)) return false;
    if (jacobians[1]) {
      Eigen::Map<RowMajor23> d_point_out(jacobians[1]);
      d_point_out = d_point;
    }
    if (jacobians[3]) {
      Eigen::Map<Eigen::Matrix<double, 2, kExpression, Eigen::RowMajor>> d_delta(jacobians[3]);
      d_delta = d_point * basis_;
    }
    return true;
  }

 private:
  std::unique_ptr<ceres::CostFunction> rigid_;
  Basis basis_;
};

}  // namespace facemvs::sfm_internal
