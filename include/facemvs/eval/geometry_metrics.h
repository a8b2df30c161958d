// Surface accuracy and completeness in the DTU style (Aanaes et al., "Large-Scale Data for
// Multiple-View Stereopsis", IJCV 2016): both surfaces sampled densely, point-to-surface
// distances both ways, outliers cut, precision / recall / F-score at a threshold.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <vector>

#include "facemvs/core/mesh.h"
#include "facemvs/core/sparse_model.h"

namespace facemvs {

enum class EvalRegion {
  kFace,  // reference seen by >= min_views cameras, inside the cone around the face direction
  kAll,
};

struct GeometryEvalOptions {
  EvalRegion region = EvalRegion::kFace;
  double sample_spacing_m = 0.0002;  // surfaces sampled at about this spacing
  double outlier_m = 0.02;           // distances at or above this are dropped from mean/median
  double threshold_m = 0.001;        // precision / recall threshold
  int min_views = 2;
  // Face cone: half-angle around the direction from the head centre to the mean camera.
  double face_cone_deg = 55;
  uint32_t seed = 1;
  // Keep the reference samples farther than threshold_m from the target (GeometryMetrics::missed).
  bool keep_missed = false;
  void Check() const;
};

struct GeometryMetrics {
  double accuracy_mean_mm = 0, accuracy_median_mm = 0;
  double completeness_mean_mm = 0, completeness_median_mm = 0;
  double overall_mm = 0;
  double precision = 0, recall = 0, fscore = 0;  // at threshold_m
  int64_t reference_samples = 0, target_samples = 0;
  // With keep_missed: where the reconstruction is missing (reference frame).
  std::vector<Eigen::Vector3d> missed;
  nlohmann::json ToJson(const GeometryEvalOptions& options) const;
};

// Uniform random samples on a mesh surface with their face normals.
struct SurfaceSamples {
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector3d> normals;
};
SurfaceSamples SampleSurface(const TriangleMesh& mesh, double spacing, uint32_t seed);

// `target` is a mesh (sampled) or a point cloud (used as is). `cameras` define the face
// region and are required for EvalRegion::kFace.
GeometryMetrics EvaluateGeometry(const TriangleMesh& reference, const TriangleMesh& target,
                                 const SparseModel* cameras, const GeometryEvalOptions& options);

// Distance of every vertex of `target` (mapped by `target_to_reference`) to the surface of
// `reference`, in metres.
std::vector<double> DistancesToMesh(const TriangleMesh& reference, const TriangleMesh& target,
                                    const Sim3d& target_to_reference = Sim3d());

// The similarity mapping estimated camera centres onto true ones, matched by image name.
Sim3d AlignCameraCenters(const SparseModel& estimated, const SparseModel& truth);
void TransformMesh(const Sim3d& sim, TriangleMesh* mesh);

// Refines an alignment of `target` (already roughly aligned, within a few millimetres) to the
// reference surface by trimmed point-to-plane similarity ICP (Chen & Medioni 1992), over target
// points whose closest reference point lies in the evaluation region. Camera centres fix a
// frame only as well as the cameras are known; the surface itself fixes it to a fraction of
// the accuracy being measured. Returns the correction (reference frame to reference frame).
Sim3d RefineAlignmentToReference(const TriangleMesh& reference, const TriangleMesh& target,
                                 const SparseModel* cameras, const GeometryEvalOptions& options,
                                 double max_distance_m = 0.002, int iterations = 30);

}  // namespace facemvs
