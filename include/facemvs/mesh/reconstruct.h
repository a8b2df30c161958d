// Surface reconstruction of the fused, oriented points with CGAL and clean-up with OpenMesh:
// screened-free Poisson (Kazhdan et al., "Poisson Surface Reconstruction", SGP 2006) or
// advancing front (Cohen-Steiner & Da, "A greedy Delaunay-based surface reconstruction
// algorithm", Visual Computer 2004), trimmed where no input point is near, then small
// components removed, small holes filled, Taubin smoothing ("A signal processing approach to
// fair surface design", SIGGRAPH 1995), quadric decimation (Garland & Heckbert 1997).
#pragma once

#include <string>

#include "facemvs/core/mesh.h"

namespace facemvs {

struct MeshOptions {
  // advancing_front interpolates the points (fast; no invented surface); poisson
  // approximates them (smoother, closes gaps, about ten times slower here).
  std::string method = "advancing_front";
  // Input points are thinned to one per cell of this size, in the cloud's unit (0: as given;
  // < 0: automatic, grid_spacings x the median nearest-neighbour distance, coarser where needed
  // to keep at most max_points). The cloud's unit is metres only once the scale is known, so
  // the automatic grid follows the photos' resolution instead (0.36 mm on a 0.6 m, 800 px face).
  double grid = -1;
  double grid_spacings = 0.9;
  int64_t max_points = 250000;  // about 0.35 mm apart over a face
  // After thinning: at most this fraction of points, the farthest from their 24 neighbours,
  // removed, and of those only the ones farther than outlier_spacings x the cloud's average
  // spacing over the same neighbours; the rest smoothed onto jets over smooth_neighbours (0:
  // neither). The fraction alone took the sparse points of smooth skin, on which the surface
  // hangs there, and the face model's fill: mesh recall at 1 mm on 10 realistic photos of the
  // scan (seeds 5, 6, 7) 0.828, 0.819, 0.892 -> 0.932, 0.871, 0.965; the real Buddha's
  // held-out PSNR 24.69 -> 24.84 dB (3 spacings: 0.857 on seed 6, 24.81 dB; none removed:
  // 0.875, 24.83 dB).
  double outlier_fraction = 0.02;
  double outlier_spacings = 4.0;
  int smooth_neighbours = 24;
  // Poisson surface mesher: largest facet radius and surface distance, in average spacings
  // (CGAL's defaults, 30 and 0.375, are for coarse overviews, not 0.1 mm faces).
  double poisson_facet_spacings = 2.0;
  double poisson_distance_spacings = 0.25;
  // Faces farther than this many average spacings from every input point are cut (Poisson
  // closes the surface where the photos saw nothing).
  double trim_spacings = 4.0;
  // Faces with an edge longer than this many average spacings are cut: advancing front spans
  // gaps between separate surfaces (a head and a wall) with long thin facets.
  double max_edge_spacings = 8.0;
  double min_component_fraction = 0.02;  // smaller connected pieces are removed
  // Boundary loops up to this length are filled (at 0.35 mm spacing, 400 edges is a hole
  // about 40 mm across: the parted lips or an eye the photos did not resolve).
  int max_hole_edges = 400;
  int taubin_iterations = 5;             // 0: none
  int target_faces = 0;                  // quadric decimation to this many faces (0: none)
  void Check() const;
};

struct MeshSummary {
  int64_t input_points = 0, used_points = 0;
  double grid = 0;     // the grid used (0: none)
  double spacing = 0;  // average spacing of the used points
  int64_t outliers_removed = 0;
  int64_t faces_reconstructed = 0, faces_trimmed = 0, long_faces_cut = 0, components_removed = 0,
          holes_filled = 0;
  int64_t vertices = 0, faces = 0;
  int boundary_loops = 0;
  bool manifold = false;
  double seconds = 0;
};

// `cloud` needs normals (oriented outwards) for Poisson. CGAL 5.5 breaks ties between equal
// priorities by heap address (advancing front's border set, Poisson's mesher), so the result
// is reproducible for the same process history, not across arbitrary ones; run it in a fresh
// process with fixed arguments (as `facemvs run` does) for bitwise-repeatable meshes.
TriangleMesh ReconstructSurface(const TriangleMesh& cloud, const MeshOptions& options,
                                MeshSummary* summary = nullptr);

struct MeshStageOptions {
  std::string workspace;
  std::string input;  // empty: WS/fused_regularized.ply when present, else WS/fused.ply
  MeshOptions mesh;
  void Check() const;
};

// Writes WS/mesh/mesh.ply.
MeshSummary RunMeshStage(const MeshStageOptions& options);

// Boundary loops of a mesh (vertex index cycles), for hole checks.
std::vector<std::vector<int>> BoundaryLoops(const TriangleMesh& mesh);

}  // namespace facemvs
