// Texture atlas: the mesh cut into charts, each flattened with CGAL's least-squares conformal
// maps (Levy et al., "Least squares conformal maps for automatic texture atlas generation",
// SIGGRAPH 2002) and packed into one square image.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "facemvs/core/mesh.h"

namespace facemvs {

struct AtlasOptions {
  // Texels per metre of surface; the texture stage sets it from the photos' resolution.
  double texels_per_metre = 2000;
  // Largest atlas side in texels; the density is lowered when the charts do not fit.
  int max_size = 8192;
  // Empty texels between charts, so that bilinear and mipmapped lookups never mix charts.
  int gutter = 4;
  void Check() const;
};

struct UvAtlas {
  int size = 0;                               // the atlas is size x size texels
  double texels_per_metre = 0;                // after any reduction to fit
  std::vector<Eigen::Vector2f> texcoords;     // OBJ convention: v = 0 is the bottom row
  std::vector<Eigen::Vector3i> face_texcoords;  // per face into texcoords
  std::vector<int> face_chart;                // chart of each face
  int charts = 0;
  int conformal_charts = 0;  // flattened by LSCM; the rest (degenerate) by plane projection
  int64_t flipped_faces = 0;  // faces whose UV triangle is mirrored against its chart
  double coverage = 0;        // fraction of the atlas inside charts
};

// Connected groups of faces with the same label (for example each face's best view), with
// isolated labels absorbed by their neighbours, then split along their longest axis until
// each is a topological disc, as a conformal flattening needs.
std::vector<std::vector<int>> SegmentCharts(const TriangleMesh& mesh,
                                            const std::vector<int>& face_label);

UvAtlas BuildAtlas(const TriangleMesh& mesh, const std::vector<std::vector<int>>& charts,
                   const AtlasOptions& options);

}  // namespace facemvs
