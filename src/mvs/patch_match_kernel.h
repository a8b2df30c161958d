// Private to the mvs module: the cost of plane hypotheses for up to eight reference pixels of
// one row at once (one SIMD lane each), the inner loop of PatchMatch. Coordinates are pixel
// indices (pixel centres at integers) in both images.
#pragma once

#include <cstdint>
#include <vector>

namespace facemvs::internal {

constexpr int kPmLanes = 8;
constexpr int kPmMaxSamples = 121;  // an 11 x 11 patch at step 1
constexpr float kPmNoMatch = 2.0f;  // cost of a hypothesis that cannot be compared
// Patch variances below this (intensity std 0.001, a tenth of an 8-bit step) carry no texture.
constexpr float kPmMinVariance = 1e-6f;

struct PmImage {
  const float* data = nullptr;  // row-major float intensities in [0, 1]
  int width = 0, height = 0, stride = 0;
};

// A source image for bilinear sampling: per pixel the 2 x 2 block it starts (x, y), (x+1, y),
// (x, y+1), (x+1, y+1) as four 8-bit intensities in one 32-bit word, so that a sample costs
// one gathered element instead of four (GPU stereo samples 8-bit textures the same way).
struct PmQuadImage {
  std::vector<uint32_t> quads;
  int width = 0, height = 0;  // of the image; quads has width x height entries
  explicit PmQuadImage(const PmImage& image);
};

// The sparse patch: sample offsets and their spatial weights.
struct PmWindow {
  std::vector<float> dx, dy, spatial;
  float radius;  // the samples lie within [-radius, radius]^2
  PmWindow(int radius, int step);
  int size() const { return static_cast<int>(dx.size()); }
};

// The reference side of up to eight pixels (x[lane], y) of one row: per sample and lane the
// normalised bilateral weight and the reference intensity minus its weighted mean.
struct alignas(32) PmPatch {
  float w[kPmMaxSamples][kPmLanes];
  float r[kPmMaxSamples][kPmLanes];
  float x[kPmLanes];
  float var_r[kPmLanes];  // weighted variance of the reference intensities
  float y = 0;
  int lanes = 0, samples = 0;
};

void BuildPatch(const PmImage& ref, const PmWindow& window, float sigma_color, int y,
                const int* x, int lanes, PmPatch* patch);
// The same in plain C++ (what the vectorised version is tested against).
void BuildPatchScalar(const PmImage& ref, const PmWindow& window, float sigma_color, int y,
                      const int* x, int lanes, PmPatch* patch);

// Source pixel index of reference pixel index q on the plane of a lane: the dehomogenised
// A q + b (m . q), A = K_s R K_r^-1 and b = K_s t in index coordinates, m = K_r^-T n / (n . X)
// for the plane through X with normal n (reference camera coordinates).
struct PmSourceGeometry {
  float a[9];
  float b[3];
};

// 1 - weighted NCC per lane, kPmNoMatch where the patch leaves the source image, lies behind
// it, or either side has no texture. m0..m2: the plane terms of each lane.
void EvaluatePatch(const PmPatch& patch, const PmWindow& window, const PmQuadImage& source,
                   const PmSourceGeometry& geometry, const float* m0, const float* m1,
                   const float* m2, float* cost);
// The same in plain C++ (what the vectorised version is tested against).
void EvaluatePatchScalar(const PmPatch& patch, const PmWindow& window, const PmQuadImage& source,
                         const PmSourceGeometry& geometry, const float* m0, const float* m1,
                         const float* m2, float* cost);

// What the geometric pass needs of one source: the way back from a source pixel and its
// depth to the reference, and the source's earlier depth map (metres along its axis, 0 = none).
struct PmBackProjection {
  float m[9];  // K_r R^T K_s^-1: a source pixel's ray in reference pixel terms
  float c[3];  // K_r R^T t
  const float* depth = nullptr;
  int width = 0, height = 0, stride = 0;  // of the depth map, in floats
};

// Per lane, the reprojection error (px) of reference pixel (x[lane], y) at depth[lane] through
// the source's depth map and back (Schoenberger et al., ECCV 2016), capped at `cap`; `cap`
// where the point falls behind or outside the source or on a pixel without depth. The source
// pixel is the one nearest the projection. The arithmetic runs on all lanes at once; only the
// depth look-up is per lane.
void ForwardBackwardErrors(const PmSourceGeometry& forward, const PmBackProjection& back,
                           const float* x, float y, const float* depth, float cap, float* error);
// The same in plain C++ (what the vectorised version is tested against).
void ForwardBackwardErrorsScalar(const PmSourceGeometry& forward, const PmBackProjection& back,
                                 const float* x, float y, const float* depth, float cap,
                                 float* error);

// Deterministic uniform numbers in [0, 1) from a pixel, an iteration and a draw index, so
// that results do not depend on the thread schedule.
inline float PmRandom(uint32_t seed, uint32_t x, uint32_t y, uint32_t k) {
  uint32_t h = seed * 0x9E3779B1u ^ x * 0x85EBCA77u ^ y * 0xC2B2AE3Du ^ k * 0x27D4EB2Fu;
  h ^= h >> 16;
  h *= 0x7FEB352Du;
  h ^= h >> 15;
  h *= 0x846CA68Bu;
  h ^= h >> 16;
  return static_cast<float>(h >> 8) * (1.0f / 16777216.0f);
}

}  // namespace facemvs::internal
