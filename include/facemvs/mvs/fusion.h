// Fusion of depth maps into one oriented, coloured point cloud, in the manner of COLMAP's
// stereo_fusion (Schoenberger et al., "Pixelwise View Selection for Unstructured Multi-View
// Stereo", ECCV 2016): a pixel's point is merged with the points of other views that agree in
// depth, reprojection and normal, and kept when enough views agree.
#pragma once

#include <string>

#include "facemvs/core/mesh.h"

namespace facemvs {

struct FusionOptions {
  std::string workspace;
  std::string depth_type = "geometric";  // which depth maps: geometric | photometric
  int min_views = 3;
  int min_points = 100;  // fewer: the photos show no common surface (the mesh needs 100)
  double max_reprojection_px = 2.0;
  double max_relative_depth = 0.01;
  double max_normal_deg = 20;
  // The subject: points inside the image of at least this fraction of the views. What every
  // camera of a walk-around looks at stays; the room behind, which a few see, goes (0: keep all).
  double min_frustum_fraction = 0.5;
  void Check() const;
};

struct FusionSummary {
  int views = 0;
  int64_t points = 0;
  int64_t outside_subject = 0;  // merged points dropped by min_frustum_fraction
  double seconds = 0;
};

// Reads WS/dense (images, sparse, stereo maps) and writes WS/fused.ply.
FusionSummary RunFusion(const FusionOptions& options, TriangleMesh* cloud = nullptr);

}  // namespace facemvs
