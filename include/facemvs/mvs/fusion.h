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
  // And at least this share of the views that face the point: its normal within facing_deg
  // of the direction to the camera, the point inside the image, and no depth of that view in
  // front of it. Points few of many views agree on are the noisy ones. On 24 realistic
  // 1600x1200 photos of the scan and of two 3DMM identities (cameras from COLMAP) the fused
  // accuracy medians went 0.150, 0.160, 0.135 -> 0.132, 0.138, 0.121 mm (recall at 1 mm
  // -0.004 at most); on the real Buddha (67 views) the held-out PSNR on covered pixels 26.12 ->
  // 26.42 dB, SSIM 0.827 -> 0.838, but a rim a pixel wide more along the outlines is missed
  // (PSNR 23.35 -> 23.19 dB). With 10 photos over 180 degrees min_views is the bound.
  double min_view_share = 0.25;
  double facing_deg = 75;
  int min_points = 100;  // fewer: the photos show no common surface (the mesh needs 100)
  double max_reprojection_px = 2.0;
  double max_relative_depth = 0.01;
  double max_normal_deg = 20;
  // The subject: points inside the image of at least this fraction of the views. What every
  // camera of a walk-around looks at stays; the room behind, which a few see, goes (0: keep all).
  double min_frustum_fraction = 0.5;
  // Skip the views a point's surface turns more than 90 + max_normal_deg degrees from, when
  // every normal map holds unit normals facing its camera (as facemvs's do): such a view can
  // neither match nor face the point, so the result is the same (a test turns it off to check).
  bool skip_turned_away = true;
  void Check() const;
};

struct FusionSummary {
  int views = 0;
  int64_t points = 0;
  int64_t outside_subject = 0;  // merged points dropped by min_frustum_fraction
  int64_t lookups = 0;          // of a seed in another view's depth map
  int64_t skipped_turned_away = 0;  // lookups skip_turned_away spared
  double seconds = 0;
};

// Reads WS/dense (images, sparse, stereo maps) and writes WS/fused.ply.
FusionSummary RunFusion(const FusionOptions& options, TriangleMesh* cloud = nullptr);

}  // namespace facemvs
