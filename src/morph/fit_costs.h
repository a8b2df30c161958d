// Private to the morph module: the residuals of the 3DMM fit, shared with its test.
#pragma once

#include <ceres/ceres.h>
#include <ceres/normal_prior.h>
#include <ceres/rotation.h>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>

namespace facemvs::internal {

// Pose block: angle-axis (3), translation (3), log scale (1) of model_from_world, so that a
// world point p lies at y = exp(ls) R(aa) p + t in the metric model frame.
constexpr int kPoseSize = 7;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

template <typename T>
void ModelFromWorld(const T* pose, const T* p, T* y) {
  T rotated[3];
  ceres::AngleAxisRotatePoint(pose, p, rotated);
  const T s = exp(pose[6]);
  for (int i = 0; i < 3; ++i) y[i] = s * rotated[i] + pose[3 + i];
}

// Rows of the fit in the model frame: row r measures w_r (A_r c + b_r - N_r y(p_r)) against
// the model surface x(c) = A c + b (linear in the coefficients c) for a landmark (three rows,
// N = I) or a point-to-plane term (one row, N = n^T).
//
// The likelihood belongs to the world frame, where the photos' noise lives: a model-frame
// residual is a world one divided by the scale s = world_from_model scale. Written in the model
// frame with fixed sigmas, a fit gains by inflating s (every misfit looks smaller) and shrinking
// the face, which biases the metric scale by several percent. So every row carries
// sqrt(phi) = s / s_ref, s_ref being the scale the sigmas refer to.
//
// The coefficients enter linearly and are projected out (variable projection; Golub & Pereyra,
// SIAM J. Numer. Anal. 1973): for a pose, c*(pose) minimises
//   phi |Aw c + e|^2 + prior^2 |c|^2,  Aw = W A, e = W (b - N y(pose)),
// in closed form through the eigen-decomposition of H = Aw^T Aw (formed once per
// correspondence update), and Ceres optimises the pose on the residual
//   [sqrt(phi) (Aw c* + e); prior c*],
// whose Jacobian with c* held fixed gives the exact gradient (Kaufman's Gauss-Newton step).
class ProjectedFit {
 public:
  ProjectedFit(const RowMatrix& a, const Eigen::VectorXd& b, const RowMatrix& n,
               RowMatrix points, const Eigen::VectorXd& w, double prior, double scale_ref)
      : aw_(w.asDiagonal() * a), wb_(w.cwiseProduct(b)), wn_(w.asDiagonal() * n),
        points_(std::move(points)), prior_(prior), scale_ref_(scale_ref) {
    // A general product: Eigen runs it on all OpenMP threads.
    const Eigen::MatrixXd h = aw_.transpose() * aw_;
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(h);
    v_ = eigen.eigenvectors();
    lambda_ = eigen.eigenvalues().cwiseMax(0.0);
  }
  int m() const { return static_cast<int>(aw_.rows()); }
  int P() const { return static_cast<int>(aw_.cols()); }

  // D = sum_i log(1 + phi lambda_i / prior^2) = log det G - P log prior^2 >= 0, and dD/dls.
  double LogDet(const double* pose, double* derivative) const {
    const double phi = std::pow(SqrtPhi(pose), 2), p2 = prior_ * prior_;
    double d = 0, dd = 0;
    for (int i = 0; i < lambda_.size(); ++i) {
      d += std::log1p(phi * lambda_[i] / p2);
      dd += -2 * phi * lambda_[i] / (phi * lambda_[i] + p2);
    }
    if (derivative) *derivative = dd;
    return d;
  }

  // sqrt(phi) of a pose (log scale is model_from_world, so s = exp(-ls)).
  double SqrtPhi(const double* pose) const { return std::exp(-pose[6]) / scale_ref_; }

  // e(pose) and, when de is given, de/dpose (m x 7).
  void Error(const double* pose_values, Eigen::VectorXd* e, RowMatrix* de) const {
    using Jet = ceres::Jet<double, kPoseSize>;
    Jet pose[kPoseSize];
    for (int i = 0; i < kPoseSize; ++i) pose[i] = Jet(pose_values[i], i);
    e->resize(m());
    if (de) de->resize(m(), kPoseSize);
    for (int r = 0; r < m(); ++r) {
      const Jet p[3] = {Jet(points_(r, 0)), Jet(points_(r, 1)), Jet(points_(r, 2))};
      Jet y[3];
      ModelFromWorld(pose, p, y);
      double ny = 0;
      for (int k = 0; k < 3; ++k) ny += wn_(r, k) * y[k].a;
      (*e)[r] = wb_[r] - ny;
      if (de) {
        for (int i = 0; i < kPoseSize; ++i) {
          double d = 0;
          for (int k = 0; k < 3; ++k) d += wn_(r, k) * y[k].v[i];
          (*de)(r, i) = -d;
        }
      }
    }
  }

  // G^-1 x with G = phi H + prior^2 I.
  Eigen::VectorXd SolveG(double phi, const Eigen::VectorXd& x) const {
    const Eigen::VectorXd d = (phi * lambda_.array() + prior_ * prior_).inverse().matrix();
    return v_ * d.asDiagonal() * (v_.transpose() * x);
  }

  // The optimal coefficients for a pose.
  Eigen::VectorXd Coefficients(const double* pose, const Eigen::VectorXd& e) const {
    const double phi = std::pow(SqrtPhi(pose), 2);
    return -phi * SolveG(phi, aw_.transpose() * e);
  }

  // Residual [sqrt(phi) (Aw c* + e); prior c*] (m + P) and, when jacobian is given, its
  // derivative in the pose: with c* held fixed (Kaufman) or, `total`, through c* as well.
  void Residual(const double* pose, Eigen::VectorXd* residual, RowMatrix* jacobian,
                bool total = false) const {
    Eigen::VectorXd e;
    RowMatrix de;
    Error(pose, &e, jacobian ? &de : nullptr);
    const double sqrt_phi = SqrtPhi(pose), phi = sqrt_phi * sqrt_phi;
    const Eigen::VectorXd c = Coefficients(pose, e);
    const Eigen::VectorXd fit = aw_ * c + e;
    residual->resize(m() + P());
    residual->head(m()) = sqrt_phi * fit;
    residual->tail(P()) = prior_ * c;
    if (!jacobian) return;
    jacobian->setZero(m() + P(), kPoseSize);
    jacobian->topRows(m()) = sqrt_phi * de;
    jacobian->col(6).head(m()) -= sqrt_phi * fit;  // d sqrt(phi) / d ls = -sqrt(phi)
    if (!total) return;
    // dc*/dpose: c* = -phi G^-1 Aw^T e with G = phi H + prior^2 I.
    Eigen::MatrixXd dc(P(), kPoseSize);
    for (int i = 0; i < kPoseSize; ++i) dc.col(i) = -phi * SolveG(phi, aw_.transpose() * de.col(i));
    // phi depends on ls: d phi = -2 phi d ls, and dG = H d phi.
    const Eigen::VectorXd u = aw_.transpose() * e;
    const Eigen::VectorXd gu = SolveG(phi, u);
    const Eigen::VectorXd hgu = v_ * lambda_.asDiagonal() * (v_.transpose() * gu);
    dc.col(6) += 2 * phi * gu - 2 * phi * phi * SolveG(phi, hgu);
    jacobian->topRows(m()) += sqrt_phi * (aw_ * dc);
    jacobian->bottomRows(P()) += prior_ * dc;
  }

 private:
  RowMatrix aw_;
  Eigen::VectorXd wb_;
  RowMatrix wn_, points_;
  double prior_, scale_ref_;
  Eigen::MatrixXd v_;
  Eigen::VectorXd lambda_;
};

// The Occam factor of the projected coefficients: integrating them out of the posterior
// (instead of maximising over them) adds (1/2) log det G to the cost. Without it the joint
// maximum shrinks all coefficients at once and lets the scale grow to compensate, since a
// 3DMM's identity space holds most of a uniform scaling (MacKay, "Bayesian interpolation",
// Neural Computation 1992). One residual sqrt(D), D as in ProjectedFit::LogDet.
class OccamCost : public ceres::CostFunction {
 public:
  explicit OccamCost(const ProjectedFit* fit) : fit_(fit) {
    set_num_residuals(1);
    mutable_parameter_block_sizes()->push_back(kPoseSize);
  }
  static ceres::CostFunction* Create(const ProjectedFit* fit) { return new OccamCost(fit); }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    double derivative = 0;
    const double d = fit_->LogDet(parameters[0], &derivative);
    residuals[0] = std::sqrt(std::max(d, 1e-300));
    if (jacobians && jacobians[0]) {
      std::fill(jacobians[0], jacobians[0] + kPoseSize, 0.0);
      jacobians[0][6] = derivative / (2 * residuals[0]);
    }
    return true;
  }

 private:
  const ProjectedFit* fit_;
};

// Ceres' view of the projected fit: one residual block over the pose.
class ProjectedPoseCost : public ceres::CostFunction {
 public:
  explicit ProjectedPoseCost(const ProjectedFit* fit) : fit_(fit) {
    set_num_residuals(fit->m() + fit->P());
    mutable_parameter_block_sizes()->push_back(kPoseSize);
  }
  static ceres::CostFunction* Create(const ProjectedFit* fit) { return new ProjectedPoseCost(fit); }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    Eigen::VectorXd r;
    RowMatrix j;
    const bool want = jacobians && jacobians[0];
    fit_->Residual(parameters[0], &r, want ? &j : nullptr, true);
    Eigen::Map<Eigen::VectorXd>(residuals, r.size()) = r;
    if (want) Eigen::Map<RowMatrix>(jacobians[0], j.rows(), kPoseSize) = j;
    return true;
  }

 private:
  const ProjectedFit* fit_;
};

}  // namespace facemvs::internal
