// Fitting a 3D Morphable Model to 3D landmarks and an oriented point cloud: a similarity from
// the landmarks (Umeyama, "Least-squares estimation of transformation parameters between two
// point patterns", PAMI 1991, inside RANSAC), then a Ceres problem over pose, scale, identity
// and expression with point-to-plane residuals whose correspondences are re-found each outer
// iteration (ICP; Chen & Medioni 1992) and Gaussian priors on the coefficients (Blanz &
// Vetter 1999), then optional per-vertex offsets with a Laplacian smoothness term
// (non-rigid ICP in the manner of Amberg et al., CVPR 2007).
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "facemvs/core/landmarks_io.h"
#include "facemvs/core/mesh.h"
#include "facemvs/core/rigid.h"
#include "facemvs/morph/morphable_model.h"

namespace facemvs {

struct FitOptions {
  int identity_modes = 100;    // identity coefficients fitted (clamped to the model's)
  int expression_modes = 57;   // expression coefficients fitted (clamped to the model's)
  // Noise of the inputs, in metres of the model (metric) frame.
  double landmark_sigma = 0.002;
  double contour_sigma = 0.006;  // jaw-line landmarks 0-16, unreliable in profile views
  double point_sigma = 0.0005;
  double point_robust = 0.002;   // Huber scale of point-to-plane residuals
  double max_correspondence = 0.008;  // farther data points are not matched
  double max_normal_deg = 60;    // data and model normals must agree within this
  double coefficient_prior = 1;  // weight of the N(0, 1) prior on all coefficients
  // Integrate the coefficients out when estimating pose and scale (their Occam factor);
  // false maximises jointly, which biases the scale upwards.
  bool marginalize = true;
  int outer_iterations = 8;      // correspondence updates of the linear fit
  double outer_tolerance = 1e-3; // stop when the cost changes less than this, relatively
  int max_points = 50000;        // data points used (a uniform subsample beyond)
  // Vertices the data may be matched to; falls back to "face", then to all vertices.
  std::string region = "face_narrow";
  // Non-rigid refinement.
  bool nonrigid = true;
  int nonrigid_iterations = 3;
  double nonrigid_smoothness = 2.0;  // Laplacian weight relative to the data term
  double nonrigid_damping = 0.05;    // pull of offsets towards zero
  // RANSAC of the initial similarity.
  int ransac_iterations = 300;
  double ransac_inlier = 0.01;  // landmark inlier distance, model metres
  uint32_t seed = 1;
  void Check() const;
};

struct FitInput {
  std::vector<Landmark3D> landmarks;  // world frame; ids 0-67 in dlib's order
  TriangleMesh points;                // world frame, with normals; may be empty
  // A starting similarity instead of the landmarks' RANSAC estimate.
  std::optional<Sim3d> initial_world_from_model;
  // Starting coefficients (warm start); zero when empty.
  Eigen::VectorXd initial_identity, initial_expression;
};

struct FitResult {
  Sim3d world_from_model;   // point_in_world = s R x_model + t
  double scale_stddev = 0;  // of world_from_model.scale, from the landmark fit's covariance
  Eigen::VectorXd identity, expression;  // standardised coefficients
  Eigen::VectorXf shape;          // linear model shape, model frame (3N)
  Eigen::VectorXf refined_shape;  // with non-rigid offsets (== shape without refinement)
  std::string region;                // FitOptions::region the fit used
  std::vector<int> region_vertices;  // vertices the data was matched to
  int landmark_inliers = 0;
  double landmark_rms = 0;      // model metres, after the fit
  int correspondences = 0;      // data points matched in the last iteration
  double point_rms = 0;         // point-to-plane RMS, model metres (linear fit)
  double refined_point_rms = 0; // after non-rigid refinement
  double seconds = 0;
};

// Throws facemvs::Error for too few usable landmarks or ids out of range.
FitResult FitMorphableModel(const MorphableModel& model, const FitInput& input,
                            const FitOptions& options);

// The fitted mesh in the world frame (model topology), refined or linear.
TriangleMesh FittedWorldMesh(const MorphableModel& model, const FitResult& fit, bool refined);

struct RegularizeOptions {
  double max_distance = 0.003;  // fused points farther from the fitted face are dropped (model m)
  // ... up to this distance; farther ones belong to hair, ears or shoulders, which the model
  // does not describe, and are kept.
  double max_outlier_distance = 0.032;
  double support_radius = 0.0012;  // fitted-face samples with no fused point this near are added
  double sample_spacing = 0.0006;  // of the fitted surface samples
  // Holes are filled only this close to fused points: far from any observation the model's
  // guess is not trusted enough to be called a measurement. (10 mm: on 10 realistic photos,
  // where skin sheen leaves holes of a few centimetres in the forehead, mesh recall at 1 mm
  // 0.840 -> 0.855; on 24 plain views of the scan the mean accuracy of the regularized cloud
  // 0.148 -> 0.163 mm, its recall unchanged.)
  double max_fill_distance = 0.003;
  // ... and only where the fused point nearest to the hole lies this close to the fitted
  // surface: where the model agrees with the data around a hole, it is trusted inside.
  double max_rim_residual = 0.0002;
  // > 0: the median residual of the fused points within this radius of that point decides
  // instead. Steadier on wide holes (10 realistic photos, 10 mm fill: mesh recall 0.851 /
  // 0.850 for two runs whose cameras differed by 1e-6 degrees, against 0.869 / 0.846 by the
  // nearest point), but it fills less of a clean capture's small holes (24 plain views of the
  // scan: recall 0.9977 -> 0.9979 at 2 mm, -> 0.9985 by the nearest point).
  double rim_radius = 0;
  // Holes are filled on the fitted region and on the forehead above it up to this fraction
  // of the nasion-to-chin distance (ForeheadVertices; 0: the fitted region only).
  double fill_forehead = 0.5;
  void Check() const;
};

struct RegularizeSummary {
  int64_t input_points = 0, dropped = 0, added = 0, output_points = 0;
  std::vector<bool> kept;  // per input point
};

// Drops fused points the fitted face contradicts and adds points (prior = 1) where the face
// region has no fused support. Points away from the fitted region are kept as they are.
TriangleMesh RegularizeCloud(const MorphableModel& model, const FitResult& fit,
                             const TriangleMesh& cloud, const RegularizeOptions& options,
                             RegularizeSummary* summary);

}  // namespace facemvs
