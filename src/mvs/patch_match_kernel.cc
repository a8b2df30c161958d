#include "patch_match_kernel.h"

#include <algorithm>
#include <cmath>

#include "facemvs/core/error.h"

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define FACEMVS_PM_AVX2 1
#if defined(__AVX512F__) && defined(__AVX512DQ__)
#define FACEMVS_PM_AVX512 1
#endif
#endif

namespace facemvs::internal {
namespace {

// A plane seen far more obliquely from one view than from the other squeezes the patch into
// a sliver of the source: its two axes' lengths differ more than 4 times. With e1, e2 the
// patch's axes in the source, 2 |e1 x e2| / (|e1|^2 + |e2|^2) = 2k / (1 + k^2) for the axis
// ratio k, whatever the scale between the views.
constexpr float kMinSqueeze = 0.25f;
constexpr float kMinAxisMeasure = 2 * kMinSqueeze / (1 + kMinSqueeze * kMinSqueeze);

inline float CostFromSums(float var_r, float sum_s, float sum_ss, float sum_rs) {
  const float var_s = sum_ss - sum_s * sum_s;
  if (!(var_r > kPmMinVariance) || !(var_s > kPmMinVariance)) return kPmNoMatch;
  const float ncc = sum_rs / std::sqrt(var_r * var_s);
  return std::clamp(1.0f - ncc, 0.0f, 2.0f);
}

}  // namespace

PmQuadImage::PmQuadImage(const PmImage& image)
    : quads(static_cast<size_t>(image.width) * image.height), width(image.width), height(image.height) {
  FACEMVS_CHECK(width >= 2 && height >= 2);
  const auto level = [&](int x, int y) -> uint32_t {
    x = std::min(x, width - 1), y = std::min(y, height - 1);
    const float v = image.data[static_cast<size_t>(y) * image.stride + x];
    return static_cast<uint32_t>(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f));
  };
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      quads[static_cast<size_t>(y) * width + x] =
          level(x, y) | level(x + 1, y) << 8 | level(x, y + 1) << 16 | level(x + 1, y + 1) << 24;
    }
  }
}

PmWindow::PmWindow(int radius_px, int step) : radius(static_cast<float>(radius_px)) {
  FACEMVS_CHECK(radius_px >= 1 && step >= 1 && step <= radius_px);
  const float sigma = radius;
  for (int y = -radius_px; y <= radius_px; y += step) {
    for (int x = -radius_px; x <= radius_px; x += step) {
      dx.push_back(static_cast<float>(x));
      dy.push_back(static_cast<float>(y));
      spatial.push_back(std::exp(-static_cast<float>(x * x + y * y) / (2 * sigma * sigma)));
    }
  }
  FACEMVS_CHECK(size() <= kPmMaxSamples);
}

void BuildPatchScalar(const PmImage& ref, const PmWindow& window, float sigma_color, int y,
                      const int* x, int lanes, PmPatch* p) {
  FACEMVS_CHECK(lanes >= 1 && lanes <= kPmLanes);
  p->y = static_cast<float>(y);
  p->lanes = lanes;
  p->samples = window.size();
  const float inv_two_sigma2 = 1.0f / (2 * sigma_color * sigma_color);
  for (int l = 0; l < kPmLanes; ++l) {
    const int xl = x[std::min(l, lanes - 1)];
    p->x[l] = static_cast<float>(xl);
    const float center = ref.data[static_cast<size_t>(y) * ref.stride + xl];
    float sum_w = 0;
    for (int k = 0; k < p->samples; ++k) {
      const int qx = std::clamp(xl + static_cast<int>(window.dx[k]), 0, ref.width - 1);
      const int qy = std::clamp(y + static_cast<int>(window.dy[k]), 0, ref.height - 1);
      const float v = ref.data[static_cast<size_t>(qy) * ref.stride + qx];
      const float d = v - center;
      const float w = window.spatial[k] * std::exp(-d * d * inv_two_sigma2);
      p->w[k][l] = w;
      p->r[k][l] = v;
      sum_w += w;
    }
    float mean = 0;
    for (int k = 0; k < p->samples; ++k) {
      p->w[k][l] /= sum_w;
      mean += p->w[k][l] * p->r[k][l];
    }
    float var = 0;
    for (int k = 0; k < p->samples; ++k) {
      p->r[k][l] -= mean;
      var += p->w[k][l] * p->r[k][l] * p->r[k][l];
    }
    p->var_r[l] = var;
  }
}

#ifdef FACEMVS_PM_AVX2
namespace {

// e^x for x <= 0 (the bilateral weights): 2^n e^r with |r| <= ln 2 / 2 and a degree-6
// polynomial (relative error about 2e-7); below -87 it gives 0.
inline __m256 ExpNonPositive(__m256 x) {
  const __m256 lo = _mm256_set1_ps(-87.0f);
  const __m256 under = _mm256_cmp_ps(x, lo, _CMP_LT_OQ);
  x = _mm256_max_ps(x, lo);
  const __m256 n = _mm256_round_ps(_mm256_mul_ps(x, _mm256_set1_ps(1.44269504f)),
                                   _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  // r = x - n ln 2, with ln 2 split so that n ln2_hi is exact.
  __m256 r = _mm256_fnmadd_ps(n, _mm256_set1_ps(0.693359375f), x);
  r = _mm256_fnmadd_ps(n, _mm256_set1_ps(-2.12194440e-4f), r);
  __m256 p = _mm256_set1_ps(1.0f / 720);
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 120));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 24));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 6));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(0.5f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f));
  const __m256i e =
      _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)), 23);
  return _mm256_andnot_ps(under, _mm256_mul_ps(p, _mm256_castsi256_ps(e)));
}

}  // namespace

void BuildPatch(const PmImage& ref, const PmWindow& window, float sigma_color, int y, const int* x,
                int lanes, PmPatch* p) {
  FACEMVS_CHECK(lanes >= 1 && lanes <= kPmLanes);
  p->y = static_cast<float>(y);
  p->lanes = lanes;
  p->samples = window.size();
  alignas(32) int xs[kPmLanes];
  for (int l = 0; l < kPmLanes; ++l) {
    xs[l] = x[std::min(l, lanes - 1)];
    p->x[l] = static_cast<float>(xs[l]);
  }
  const __m256i vx = _mm256_load_si256(reinterpret_cast<const __m256i*>(xs));
  const __m256i x_max = _mm256_set1_epi32(ref.width - 1), zero_i = _mm256_setzero_si256();
  const __m256 center = _mm256_i32gather_ps(ref.data + static_cast<size_t>(y) * ref.stride, vx, 4);
  const __m256 neg_inv = _mm256_set1_ps(-1.0f / (2 * sigma_color * sigma_color));
  __m256 sum_w = _mm256_setzero_ps();
  for (int k = 0; k < p->samples; ++k) {
    const int qy = std::clamp(y + static_cast<int>(window.dy[k]), 0, ref.height - 1);
    const __m256i qx = _mm256_min_epi32(
        _mm256_max_epi32(_mm256_add_epi32(vx, _mm256_set1_epi32(static_cast<int>(window.dx[k]))),
                         zero_i),
        x_max);
    const __m256 v = _mm256_i32gather_ps(ref.data + static_cast<size_t>(qy) * ref.stride, qx, 4);
    const __m256 d = _mm256_sub_ps(v, center);
    const __m256 w = _mm256_mul_ps(_mm256_set1_ps(window.spatial[k]),
                                   ExpNonPositive(_mm256_mul_ps(_mm256_mul_ps(d, d), neg_inv)));
    _mm256_store_ps(p->w[k], w);
    _mm256_store_ps(p->r[k], v);
    sum_w = _mm256_add_ps(sum_w, w);
  }
  const __m256 inv_sum = _mm256_div_ps(_mm256_set1_ps(1.0f), sum_w);
  __m256 mean = _mm256_setzero_ps();
  for (int k = 0; k < p->samples; ++k) {
    const __m256 w = _mm256_mul_ps(_mm256_load_ps(p->w[k]), inv_sum);
    _mm256_store_ps(p->w[k], w);
    mean = _mm256_fmadd_ps(w, _mm256_load_ps(p->r[k]), mean);
  }
  __m256 var = _mm256_setzero_ps();
  for (int k = 0; k < p->samples; ++k) {
    const __m256 r = _mm256_sub_ps(_mm256_load_ps(p->r[k]), mean);
    _mm256_store_ps(p->r[k], r);
    var = _mm256_fmadd_ps(_mm256_mul_ps(_mm256_load_ps(p->w[k]), r), r, var);
  }
  _mm256_store_ps(p->var_r, var);
}
#else
void BuildPatch(const PmImage& ref, const PmWindow& window, float sigma_color, int y, const int* x,
                int lanes, PmPatch* p) {
  BuildPatchScalar(ref, window, sigma_color, y, x, lanes, p);
}
#endif

void EvaluatePatchScalar(const PmPatch& p, const PmWindow& window, const PmQuadImage& src,
                         const PmSourceGeometry& g, const float* m0, const float* m1,
                         const float* m2, float* cost) {
  const float x_max = static_cast<float>(src.width - 1), y_max = static_cast<float>(src.height - 1);
  for (int l = 0; l < kPmLanes; ++l) {
    float h[9];
    const float m[3] = {m0[l], m1[l], m2[l]};
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) h[3 * i + j] = g.a[3 * i + j] + g.b[i] * m[j];
    }
    const auto project = [&](float qx, float qy, float* sx, float* sy) {
      const float u0 = h[0] * qx + h[1] * qy + h[2];
      const float u1 = h[3] * qx + h[4] * qy + h[5];
      const float u2 = h[6] * qx + h[7] * qy + h[8];
      *sx = u0 / u2, *sy = u1 / u2;
      return u2 > 1e-6f && *sx >= 0 && *sy >= 0 && *sx <= x_max && *sy <= y_max;
    };
    bool ok = true;
    const float r = window.radius;
    const float corners[4][2] = {{-r, -r}, {r, -r}, {r, r}, {-r, r}};
    float px[4], py[4];
    for (int c = 0; c < 4; ++c) ok &= project(p.x[l] + corners[c][0], p.y + corners[c][1], &px[c], &py[c]);
    const float e1x = px[1] - px[0] + px[2] - px[3], e1y = py[1] - py[0] + py[2] - py[3];
    const float e2x = px[3] - px[0] + px[2] - px[1], e2y = py[3] - py[0] + py[2] - py[1];
    ok &= 2 * std::abs(e1x * e2y - e1y * e2x) >=
          kMinAxisMeasure * (e1x * e1x + e1y * e1y + e2x * e2x + e2y * e2y);
    if (!ok) {
      cost[l] = kPmNoMatch;
      continue;
    }
    float sum_s = 0, sum_ss = 0, sum_rs = 0;
    for (int k = 0; k < p.samples; ++k) {
      float sx, sy;
      project(p.x[l] + window.dx[k], p.y + window.dy[k], &sx, &sy);
      sx = std::max(sx, 0.0f), sy = std::max(sy, 0.0f);
      const int ix = std::min(static_cast<int>(sx), src.width - 2);
      const int iy = std::min(static_cast<int>(sy), src.height - 2);
      const float fx = sx - ix, fy = sy - iy;
      const uint32_t q = src.quads[static_cast<size_t>(iy) * src.width + ix];
      const float q00 = static_cast<float>(q & 0xFF), q01 = static_cast<float>(q >> 8 & 0xFF);
      const float q10 = static_cast<float>(q >> 16 & 0xFF), q11 = static_cast<float>(q >> 24);
      const float top = q00 + fx * (q01 - q00);
      const float bottom = q10 + fx * (q11 - q10);
      const float v = (top + fy * (bottom - top)) * (1.0f / 255.0f);
      const float ws = p.w[k][l] * v;
      sum_s += ws;
      sum_ss += ws * v;
      sum_rs += ws * p.r[k][l];
    }
    cost[l] = CostFromSums(p.var_r[l], sum_s, sum_ss, sum_rs);
  }
}

#ifdef FACEMVS_PM_AVX2
void EvaluatePatch(const PmPatch& p, const PmWindow& window, const PmQuadImage& src,
                   const PmSourceGeometry& g, const float* m0, const float* m1, const float* m2,
                   float* cost) {
  const __m256 vm0 = _mm256_loadu_ps(m0), vm1 = _mm256_loadu_ps(m1), vm2 = _mm256_loadu_ps(m2);
  __m256 h[9];
  for (int i = 0; i < 3; ++i) {
    const __m256 bi = _mm256_set1_ps(g.b[i]);
    h[3 * i + 0] = _mm256_fmadd_ps(bi, vm0, _mm256_set1_ps(g.a[3 * i + 0]));
    h[3 * i + 1] = _mm256_fmadd_ps(bi, vm1, _mm256_set1_ps(g.a[3 * i + 1]));
    h[3 * i + 2] = _mm256_fmadd_ps(bi, vm2, _mm256_set1_ps(g.a[3 * i + 2]));
  }
  const __m256 x = _mm256_load_ps(p.x), y = _mm256_set1_ps(p.y);
  const __m256 zero = _mm256_setzero_ps();
  const __m256 x_max = _mm256_set1_ps(static_cast<float>(src.width - 1));
  const __m256 y_max = _mm256_set1_ps(static_cast<float>(src.height - 1));
  // The patch lies inside the source where its four corners do with a positive depth: the
  // denominator is affine over the square, and a projective map with a positive denominator
  // keeps convex sets convex. So samples need no bounds checks; lanes that fail map every
  // sample to pixel (0, 0) instead.
  __m256 ok = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
  const float r = window.radius;
  // Corners in order around the square, for the footprint's area (shoelace).
  const float corners[4][2] = {{-r, -r}, {r, -r}, {r, r}, {-r, r}};
  __m256 px[4], py[4];
  for (int c = 0; c < 4; ++c) {
    const __m256 qx = _mm256_add_ps(x, _mm256_set1_ps(corners[c][0]));
    const __m256 qy = _mm256_add_ps(y, _mm256_set1_ps(corners[c][1]));
    const __m256 u0 = _mm256_fmadd_ps(h[0], qx, _mm256_fmadd_ps(h[1], qy, h[2]));
    const __m256 u1 = _mm256_fmadd_ps(h[3], qx, _mm256_fmadd_ps(h[4], qy, h[5]));
    const __m256 u2 = _mm256_fmadd_ps(h[6], qx, _mm256_fmadd_ps(h[7], qy, h[8]));
    px[c] = _mm256_div_ps(u0, u2), py[c] = _mm256_div_ps(u1, u2);
    ok = _mm256_and_ps(ok, _mm256_cmp_ps(u2, _mm256_set1_ps(1e-6f), _CMP_GT_OQ));
    ok = _mm256_and_ps(ok, _mm256_cmp_ps(px[c], zero, _CMP_GE_OQ));
    ok = _mm256_and_ps(ok, _mm256_cmp_ps(py[c], zero, _CMP_GE_OQ));
    ok = _mm256_and_ps(ok, _mm256_cmp_ps(px[c], x_max, _CMP_LE_OQ));
    ok = _mm256_and_ps(ok, _mm256_cmp_ps(py[c], y_max, _CMP_LE_OQ));
  }
  // The patch's axes in the source (see kMinSqueeze).
  const __m256 e1x = _mm256_sub_ps(_mm256_add_ps(px[1], px[2]), _mm256_add_ps(px[0], px[3]));
  const __m256 e1y = _mm256_sub_ps(_mm256_add_ps(py[1], py[2]), _mm256_add_ps(py[0], py[3]));
  const __m256 e2x = _mm256_sub_ps(_mm256_add_ps(px[3], px[2]), _mm256_add_ps(px[0], px[1]));
  const __m256 e2y = _mm256_sub_ps(_mm256_add_ps(py[3], py[2]), _mm256_add_ps(py[0], py[1]));
  const __m256 cross = _mm256_fmsub_ps(e1x, e2y, _mm256_mul_ps(e1y, e2x));
  const __m256 norms = _mm256_fmadd_ps(e1x, e1x, _mm256_fmadd_ps(e1y, e1y,
                                       _mm256_fmadd_ps(e2x, e2x, _mm256_mul_ps(e2y, e2y))));
  const __m256 measure = _mm256_mul_ps(_mm256_set1_ps(2.0f),
                                       _mm256_andnot_ps(_mm256_set1_ps(-0.0f), cross));
  ok = _mm256_and_ps(ok, _mm256_cmp_ps(measure, _mm256_mul_ps(_mm256_set1_ps(kMinAxisMeasure), norms),
                                       _CMP_GE_OQ));
  for (int i = 0; i < 8; ++i) h[i] = _mm256_and_ps(h[i], ok);
  h[8] = _mm256_blendv_ps(_mm256_set1_ps(1.0f), h[8], ok);
  // The patch centre's projection; samples add offsets along the two first columns of H.
  const __m256 c0 = _mm256_fmadd_ps(h[0], x, _mm256_fmadd_ps(h[1], y, h[2]));
  const __m256 c1 = _mm256_fmadd_ps(h[3], x, _mm256_fmadd_ps(h[4], y, h[5]));
  const __m256 c2 = _mm256_fmadd_ps(h[6], x, _mm256_fmadd_ps(h[7], y, h[8]));
  const __m256i ix_max = _mm256_set1_epi32(src.width - 2), iy_max = _mm256_set1_epi32(src.height - 2);
  const __m256i stride = _mm256_set1_epi32(src.width), byte = _mm256_set1_epi32(0xFF);
  const __m256 unit = _mm256_set1_ps(1.0f / 255.0f);
  const int* quads = reinterpret_cast<const int*>(src.quads.data());
  __m256 sum_s = zero, sum_ss = zero, sum_rs = zero;
  int k = 0;
#ifdef FACEMVS_PM_AVX512
// GCC 12's AVX-512 intrinsics pass _mm512_undefined_ps() as the unused merge operand, which
// -Wuninitialized reports inside its own header.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
  // Two samples per step: lanes 0-7 sample k, lanes 8-15 sample k + 1 (the gather and the
  // division have twice the width for the same instruction count).
  {
    const auto twice = [](__m256 a) { return _mm512_broadcast_f32x8(a); };
    __m512 h2[8];
    for (int i = 0; i < 8; ++i) h2[i] = twice(h[i]);
    const __m512 c0w = twice(c0), c1w = twice(c1), c2w = twice(c2);
    const __m512 zero2 = _mm512_setzero_ps(), unit2 = _mm512_set1_ps(1.0f / 255.0f);
    const __m512i ix_max2 = _mm512_set1_epi32(src.width - 2);
    const __m512i iy_max2 = _mm512_set1_epi32(src.height - 2);
    const __m512i stride2 = _mm512_set1_epi32(src.width), byte2 = _mm512_set1_epi32(0xFF);
    __m512 s2 = zero2, ss2 = zero2, rs2 = zero2;
    for (; k + 1 < p.samples; k += 2) {
      const __m512 dx = _mm512_insertf32x8(_mm512_set1_ps(window.dx[k]),
                                           _mm256_set1_ps(window.dx[k + 1]), 1);
      const __m512 dy = _mm512_insertf32x8(_mm512_set1_ps(window.dy[k]),
                                           _mm256_set1_ps(window.dy[k + 1]), 1);
      const __m512 u0 = _mm512_fmadd_ps(h2[0], dx, _mm512_fmadd_ps(h2[1], dy, c0w));
      const __m512 u1 = _mm512_fmadd_ps(h2[3], dx, _mm512_fmadd_ps(h2[4], dy, c1w));
      const __m512 u2 = _mm512_fmadd_ps(h2[6], dx, _mm512_fmadd_ps(h2[7], dy, c2w));
      const __m512 inv = _mm512_div_ps(_mm512_set1_ps(1.0f), u2);
      const __m512 sx = _mm512_max_ps(_mm512_mul_ps(u0, inv), zero2);
      const __m512 sy = _mm512_max_ps(_mm512_mul_ps(u1, inv), zero2);
      const __m512i ix = _mm512_min_epi32(_mm512_cvttps_epi32(sx), ix_max2);
      const __m512i iy = _mm512_min_epi32(_mm512_cvttps_epi32(sy), iy_max2);
      const __m512 fx = _mm512_sub_ps(sx, _mm512_cvtepi32_ps(ix));
      const __m512 fy = _mm512_sub_ps(sy, _mm512_cvtepi32_ps(iy));
      const __m512i idx = _mm512_add_epi32(_mm512_mullo_epi32(iy, stride2), ix);
      const __m512i q = _mm512_i32gather_epi32(idx, quads, 4);
      const __m512 p00 = _mm512_cvtepi32_ps(_mm512_and_si512(q, byte2));
      const __m512 p01 = _mm512_cvtepi32_ps(_mm512_and_si512(_mm512_srli_epi32(q, 8), byte2));
      const __m512 p10 = _mm512_cvtepi32_ps(_mm512_and_si512(_mm512_srli_epi32(q, 16), byte2));
      const __m512 p11 = _mm512_cvtepi32_ps(_mm512_srli_epi32(q, 24));
      const __m512 top = _mm512_fmadd_ps(fx, _mm512_sub_ps(p01, p00), p00);
      const __m512 bottom = _mm512_fmadd_ps(fx, _mm512_sub_ps(p11, p10), p10);
      const __m512 v = _mm512_mul_ps(_mm512_fmadd_ps(fy, _mm512_sub_ps(bottom, top), top), unit2);
      const __m512 ws = _mm512_mul_ps(_mm512_loadu_ps(p.w[k]), v);
      s2 = _mm512_add_ps(s2, ws);
      ss2 = _mm512_fmadd_ps(ws, v, ss2);
      rs2 = _mm512_fmadd_ps(ws, _mm512_loadu_ps(p.r[k]), rs2);
    }
    const auto fold = [](__m512 a) {
      return _mm256_add_ps(_mm512_castps512_ps256(a), _mm512_extractf32x8_ps(a, 1));
    };
    sum_s = fold(s2), sum_ss = fold(ss2), sum_rs = fold(rs2);
  }
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
#endif
  for (; k < p.samples; ++k) {
    const __m256 dx = _mm256_broadcast_ss(&window.dx[k]), dy = _mm256_broadcast_ss(&window.dy[k]);
    const __m256 u0 = _mm256_fmadd_ps(h[0], dx, _mm256_fmadd_ps(h[1], dy, c0));
    const __m256 u1 = _mm256_fmadd_ps(h[3], dx, _mm256_fmadd_ps(h[4], dy, c1));
    const __m256 u2 = _mm256_fmadd_ps(h[6], dx, _mm256_fmadd_ps(h[7], dy, c2));
    const __m256 inv = _mm256_div_ps(_mm256_set1_ps(1.0f), u2);
    // max: rounding may put a sample a hair below 0.
    const __m256 sx = _mm256_max_ps(_mm256_mul_ps(u0, inv), zero);
    const __m256 sy = _mm256_max_ps(_mm256_mul_ps(u1, inv), zero);
    const __m256i ix = _mm256_min_epi32(_mm256_cvttps_epi32(sx), ix_max);
    const __m256i iy = _mm256_min_epi32(_mm256_cvttps_epi32(sy), iy_max);
    const __m256 fx = _mm256_sub_ps(sx, _mm256_cvtepi32_ps(ix));
    const __m256 fy = _mm256_sub_ps(sy, _mm256_cvtepi32_ps(iy));
    const __m256i idx = _mm256_add_epi32(_mm256_mullo_epi32(iy, stride), ix);
    const __m256i q = _mm256_i32gather_epi32(quads, idx, 4);
    const __m256 p00 = _mm256_cvtepi32_ps(_mm256_and_si256(q, byte));
    const __m256 p01 = _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srli_epi32(q, 8), byte));
    const __m256 p10 = _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srli_epi32(q, 16), byte));
    const __m256 p11 = _mm256_cvtepi32_ps(_mm256_srli_epi32(q, 24));
    const __m256 top = _mm256_fmadd_ps(fx, _mm256_sub_ps(p01, p00), p00);
    const __m256 bottom = _mm256_fmadd_ps(fx, _mm256_sub_ps(p11, p10), p10);
    const __m256 v = _mm256_mul_ps(_mm256_fmadd_ps(fy, _mm256_sub_ps(bottom, top), top), unit);
    const __m256 ws = _mm256_mul_ps(_mm256_load_ps(p.w[k]), v);
    sum_s = _mm256_add_ps(sum_s, ws);
    sum_ss = _mm256_fmadd_ps(ws, v, sum_ss);
    sum_rs = _mm256_fmadd_ps(ws, _mm256_load_ps(p.r[k]), sum_rs);
  }
  // CostFromSums on all lanes.
  const __m256 min_var = _mm256_set1_ps(kPmMinVariance);
  const __m256 var_r = _mm256_loadu_ps(p.var_r);
  const __m256 var_s = _mm256_sub_ps(sum_ss, _mm256_mul_ps(sum_s, sum_s));
  ok = _mm256_and_ps(ok, _mm256_cmp_ps(var_r, min_var, _CMP_GT_OQ));
  ok = _mm256_and_ps(ok, _mm256_cmp_ps(var_s, min_var, _CMP_GT_OQ));
  const __m256 ncc = _mm256_div_ps(sum_rs, _mm256_sqrt_ps(_mm256_mul_ps(var_r, var_s)));
  const __m256 no_match = _mm256_set1_ps(kPmNoMatch);
  const __m256 c = _mm256_min_ps(_mm256_max_ps(_mm256_sub_ps(_mm256_set1_ps(1.0f), ncc), zero),
                                 no_match);
  _mm256_storeu_ps(cost, _mm256_blendv_ps(no_match, c, ok));
}
#else
void EvaluatePatch(const PmPatch& p, const PmWindow& window, const PmQuadImage& src,
                   const PmSourceGeometry& g, const float* m0, const float* m1, const float* m2,
                   float* cost) {
  EvaluatePatchScalar(p, window, src, g, m0, m1, m2, cost);
}
#endif

void ForwardBackwardErrorsScalar(const PmSourceGeometry& g, const PmBackProjection& back,
                                 const float* x, float y, const float* depth, float cap,
                                 float* error) {
  alignas(32) float sx[kPmLanes], sy[kPmLanes], ds[kPmLanes];
  for (int l = 0; l < kPmLanes; ++l) {
    const float qx = depth[l] * (g.a[0] * x[l] + g.a[1] * y + g.a[2]) + g.b[0];
    const float qy = depth[l] * (g.a[3] * x[l] + g.a[4] * y + g.a[5]) + g.b[1];
    const float qz = depth[l] * (g.a[6] * x[l] + g.a[7] * y + g.a[8]) + g.b[2];
    // Behind the source: a position no look-up accepts.
    const float inv = qz > 0 ? 1.0f / qz : 0.0f;
    sx[l] = qz > 0 ? qx * inv : -1.0f;
    sy[l] = qz > 0 ? qy * inv : -1.0f;
  }
  const float max_x = static_cast<float>(back.width) - 0.5f;
  const float max_y = static_cast<float>(back.height) - 0.5f;
  for (int l = 0; l < kPmLanes; ++l) {
    ds[l] = 0;
    if (!(sx[l] > -0.5f && sy[l] > -0.5f && sx[l] < max_x && sy[l] < max_y)) continue;
    const int ix = static_cast<int>(sx[l] + 0.5f), iy = static_cast<int>(sy[l] + 0.5f);
    ds[l] = back.depth[static_cast<size_t>(iy) * back.stride + ix];
  }
  const float* m = back.m;
  for (int l = 0; l < kPmLanes; ++l) {
    const float px = ds[l] * (m[0] * sx[l] + m[1] * sy[l] + m[2]) - back.c[0];
    const float py = ds[l] * (m[3] * sx[l] + m[4] * sy[l] + m[5]) - back.c[1];
    const float pz = ds[l] * (m[6] * sx[l] + m[7] * sy[l] + m[8]) - back.c[2];
    const bool valid = ds[l] > 0 && pz > 0;
    const float inv = valid ? 1.0f / pz : 0.0f;
    const float ex = px * inv - x[l], ey = py * inv - y;
    const float e = std::min(cap, std::sqrt(ex * ex + ey * ey));
    error[l] = valid ? e : cap;
  }
}

#ifdef FACEMVS_PM_AVX2
void ForwardBackwardErrors(const PmSourceGeometry& g, const PmBackProjection& back,
                           const float* x, float y, const float* depth, float cap, float* error) {
  const __m256 xv = _mm256_loadu_ps(x), yv = _mm256_set1_ps(y), d = _mm256_loadu_ps(depth);
  const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.0f);
  const __m256 half = _mm256_set1_ps(0.5f);
  const auto forward = [&](const float* a, float b) {
    const __m256 ray = _mm256_fmadd_ps(_mm256_set1_ps(a[0]), xv,
                                       _mm256_fmadd_ps(_mm256_set1_ps(a[1]), yv,
                                                       _mm256_set1_ps(a[2])));
    return _mm256_fmadd_ps(d, ray, _mm256_set1_ps(b));
  };
  const __m256 qx = forward(g.a, g.b[0]), qy = forward(g.a + 3, g.b[1]);
  const __m256 qz = forward(g.a + 6, g.b[2]);
  const __m256 inv = _mm256_div_ps(one, qz);
  const __m256 sx = _mm256_mul_ps(qx, inv), sy = _mm256_mul_ps(qy, inv);
  // Ordered comparisons: a lane behind the source (inf or NaN) fails them all.
  __m256 inside = _mm256_cmp_ps(qz, zero, _CMP_GT_OQ);
  inside = _mm256_and_ps(inside, _mm256_cmp_ps(sx, _mm256_set1_ps(-0.5f), _CMP_GT_OQ));
  inside = _mm256_and_ps(inside, _mm256_cmp_ps(sy, _mm256_set1_ps(-0.5f), _CMP_GT_OQ));
  const __m256 max_x = _mm256_set1_ps(static_cast<float>(back.width) - 0.5f);
  const __m256 max_y = _mm256_set1_ps(static_cast<float>(back.height) - 0.5f);
  inside = _mm256_and_ps(inside, _mm256_cmp_ps(sx, max_x, _CMP_LT_OQ));
  inside = _mm256_and_ps(inside, _mm256_cmp_ps(sy, max_y, _CMP_LT_OQ));
  const __m256i ix = _mm256_cvttps_epi32(_mm256_add_ps(sx, half));
  const __m256i iy = _mm256_cvttps_epi32(_mm256_add_ps(sy, half));
  __m256i index = _mm256_add_epi32(_mm256_mullo_epi32(iy, _mm256_set1_epi32(back.stride)), ix);
  index = _mm256_and_si256(index, _mm256_castps_si256(inside));
  const __m256 ds = _mm256_mask_i32gather_ps(zero, back.depth, index, inside, 4);
  const float* m = back.m;
  const auto backward = [&](const float* row, float c) {
    const __m256 ray = _mm256_fmadd_ps(_mm256_set1_ps(row[0]), sx,
                                       _mm256_fmadd_ps(_mm256_set1_ps(row[1]), sy,
                                                       _mm256_set1_ps(row[2])));
    return _mm256_fmsub_ps(ds, ray, _mm256_set1_ps(c));
  };
  const __m256 px = backward(m, back.c[0]), py = backward(m + 3, back.c[1]);
  const __m256 pz = backward(m + 6, back.c[2]);
  const __m256 valid = _mm256_and_ps(_mm256_cmp_ps(ds, zero, _CMP_GT_OQ),
                                     _mm256_cmp_ps(pz, zero, _CMP_GT_OQ));
  const __m256 inv_z = _mm256_div_ps(one, pz);
  const __m256 ex = _mm256_fmsub_ps(px, inv_z, xv), ey = _mm256_fmsub_ps(py, inv_z, yv);
  const __m256 capv = _mm256_set1_ps(cap);
  const __m256 squared = _mm256_fmadd_ps(ex, ex, _mm256_mul_ps(ey, ey));
  const __m256 e = _mm256_min_ps(capv, _mm256_sqrt_ps(squared));
  _mm256_storeu_ps(error, _mm256_blendv_ps(capv, e, valid));
}
#else
void ForwardBackwardErrors(const PmSourceGeometry& g, const PmBackProjection& back,
                           const float* x, float y, const float* depth, float cap, float* error) {
  ForwardBackwardErrorsScalar(g, back, x, y, depth, cap, error);
}
#endif

}  // namespace facemvs::internal
