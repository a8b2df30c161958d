// Private to the mvs module: fusion's first step for one row of seeds and one other view,
// four seeds at once (one double lane each): the projection into that view, the test of
// whether the point's surface turns away from it, and whether it faces it. Seeds that land
// inside the image become probes, each pixel's depth prefetched.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace facemvs::internal {

// A row's seeds, as arrays: points and unit normals (0: none) in the world frame.
struct FusionSeeds {
  std::vector<double> px, py, pz, nx, ny, nz;
  void Clear();
  void Add(const double p[3], const double n_unit[3]);
  size_t size() const { return px.size(); }
};

struct FusionView {
  double kr[9] = {};      // K R, row-major: a world point straight to homogeneous pixels
  double kt[3] = {};      // K t
  double center[3] = {};  // the camera centre in the world
  int cols = 0, rows = 0;
  const float* depth = nullptr;  // row-major, `stride` floats per row, for the prefetch
  size_t stride = 0;
};

struct FusionProbe {
  uint32_t seed;
  int x, y;
  double z;    // the seed's depth in the view
  bool faces;  // its normal within the facing angle of the direction to the camera
};

struct FusionTests {
  bool cull = false;  // skip seeds whose normal turns more than the cull angle from the camera
  double cos_cull = -2, cos_facing = 0;
};

// Appends the probes of `seeds` in `view` to `probes`, in seed order; returns how many seeds
// were culled. The AVX2 version and the plain one give the same bits (no fused multiply-add,
// the same order of operations; `FusionKernel` tests hold them to it).
int64_t ProjectSeeds(const FusionSeeds& seeds, const FusionView& view, const FusionTests& tests,
                     std::vector<FusionProbe>* probes);
int64_t ProjectSeedsScalar(const FusionSeeds& seeds, const FusionView& view,
                           const FusionTests& tests, std::vector<FusionProbe>* probes);

}  // namespace facemvs::internal
