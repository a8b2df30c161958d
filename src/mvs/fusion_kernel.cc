#include "fusion_kernel.h"

#include <cmath>

#if defined(__AVX2__)
#include <immintrin.h>
#define FACEMVS_FUSION_AVX2 1
#endif

namespace facemvs::internal {

void FusionSeeds::Clear() {
  for (std::vector<double>* v : {&px, &py, &pz, &nx, &ny, &nz}) v->clear();
}

void FusionSeeds::Add(const double p[3], const double n_unit[3]) {
  px.push_back(p[0]), py.push_back(p[1]), pz.push_back(p[2]);
  nx.push_back(n_unit[0]), ny.push_back(n_unit[1]), nz.push_back(n_unit[2]);
}

namespace {

// Seeds [begin, end) one at a time; the operations in the order the vector code does them.
int64_t ProjectRange(const FusionSeeds& s, const FusionView& v, const FusionTests& t,
                     size_t begin, size_t end, std::vector<FusionProbe>* probes) {
  int64_t culled = 0;
  for (size_t i = begin; i < end; ++i) {
    const double tx = v.center[0] - s.px[i], ty = v.center[1] - s.py[i],
                 tz = v.center[2] - s.pz[i];
    const double dot = (s.nx[i] * tx + s.ny[i] * ty) + s.nz[i] * tz;
    const double distance = std::sqrt((tx * tx + ty * ty) + tz * tz);
    if (t.cull && dot < t.cos_cull * distance) {
      ++culled;
      continue;
    }
    const double* m = v.kr;
    const double qx = ((m[0] * s.px[i] + m[1] * s.py[i]) + m[2] * s.pz[i]) + v.kt[0];
    const double qy = ((m[3] * s.px[i] + m[4] * s.py[i]) + m[5] * s.pz[i]) + v.kt[1];
    const double qz = ((m[6] * s.px[i] + m[7] * s.py[i]) + m[8] * s.pz[i]) + v.kt[2];
    if (qz <= 0) continue;
    const int x = static_cast<int>(std::floor(qx / qz));
    const int y = static_cast<int>(std::floor(qy / qz));
    if (x < 0 || y < 0 || x >= v.cols || y >= v.rows) continue;
    __builtin_prefetch(v.depth + y * v.stride + x);
    probes->push_back({static_cast<uint32_t>(i), x, y, qz, dot >= t.cos_facing * distance});
  }
  return culled;
}

}  // namespace

int64_t ProjectSeedsScalar(const FusionSeeds& seeds, const FusionView& view,
                           const FusionTests& tests, std::vector<FusionProbe>* probes) {
  return ProjectRange(seeds, view, tests, 0, seeds.size(), probes);
}

#ifdef FACEMVS_FUSION_AVX2
int64_t ProjectSeeds(const FusionSeeds& s, const FusionView& v, const FusionTests& t,
                     std::vector<FusionProbe>* probes) {
  const size_t n = s.size(), whole = n / 4 * 4;
  int64_t culled = 0;
  const __m256d cx = _mm256_set1_pd(v.center[0]), cy = _mm256_set1_pd(v.center[1]),
                cz = _mm256_set1_pd(v.center[2]);
  __m256d m[9];
  for (int k = 0; k < 9; ++k) m[k] = _mm256_set1_pd(v.kr[k]);
  const __m256d kt0 = _mm256_set1_pd(v.kt[0]), kt1 = _mm256_set1_pd(v.kt[1]),
                kt2 = _mm256_set1_pd(v.kt[2]);
  const __m256d cos_cull = _mm256_set1_pd(t.cos_cull), cos_facing = _mm256_set1_pd(t.cos_facing);
  const __m256d zero = _mm256_setzero_pd();
  const __m128i cols = _mm_set1_epi32(v.cols), rows = _mm_set1_epi32(v.rows);
  alignas(32) double z[4];
  alignas(16) int xs[4], ys[4];
  for (size_t i = 0; i < whole; i += 4) {
    const __m256d px = _mm256_loadu_pd(&s.px[i]), py = _mm256_loadu_pd(&s.py[i]),
                  pz = _mm256_loadu_pd(&s.pz[i]);
    const __m256d tx = _mm256_sub_pd(cx, px), ty = _mm256_sub_pd(cy, py),
                  tz = _mm256_sub_pd(cz, pz);
    const __m256d dot = _mm256_add_pd(
        _mm256_add_pd(_mm256_mul_pd(_mm256_loadu_pd(&s.nx[i]), tx),
                      _mm256_mul_pd(_mm256_loadu_pd(&s.ny[i]), ty)),
        _mm256_mul_pd(_mm256_loadu_pd(&s.nz[i]), tz));
    const __m256d distance = _mm256_sqrt_pd(_mm256_add_pd(
        _mm256_add_pd(_mm256_mul_pd(tx, tx), _mm256_mul_pd(ty, ty)), _mm256_mul_pd(tz, tz)));
    const int cull = t.cull ? _mm256_movemask_pd(_mm256_cmp_pd(
                                  dot, _mm256_mul_pd(cos_cull, distance), _CMP_LT_OQ))
                            : 0;
    const auto row = [&](int k, __m256d kt) {
      return _mm256_add_pd(
          _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(m[k], px), _mm256_mul_pd(m[k + 1], py)),
                        _mm256_mul_pd(m[k + 2], pz)),
          kt);
    };
    const __m256d qx = row(0, kt0), qy = row(3, kt1), qz = row(6, kt2);
    const int ahead = _mm256_movemask_pd(_mm256_cmp_pd(qz, zero, _CMP_GT_OQ));
    const __m128i x = _mm256_cvttpd_epi32(_mm256_floor_pd(_mm256_div_pd(qx, qz)));
    const __m128i y = _mm256_cvttpd_epi32(_mm256_floor_pd(_mm256_div_pd(qy, qz)));
    const __m128i inside = _mm_and_si128(
        _mm_and_si128(_mm_cmpgt_epi32(x, _mm_set1_epi32(-1)), _mm_cmpgt_epi32(cols, x)),
        _mm_and_si128(_mm_cmpgt_epi32(y, _mm_set1_epi32(-1)), _mm_cmpgt_epi32(rows, y)));
    const int in = _mm_movemask_ps(_mm_castsi128_ps(inside));
    const int faces = _mm256_movemask_pd(
        _mm256_cmp_pd(dot, _mm256_mul_pd(cos_facing, distance), _CMP_GE_OQ));
    culled += __builtin_popcount(cull);
    int keep = ~cull & ahead & in & 0xf;
    if (!keep) continue;
    _mm256_store_pd(z, qz);
    _mm_store_si128(reinterpret_cast<__m128i*>(xs), x);
    _mm_store_si128(reinterpret_cast<__m128i*>(ys), y);
    for (; keep; keep &= keep - 1) {
      const int lane = __builtin_ctz(keep);
      __builtin_prefetch(v.depth + ys[lane] * v.stride + xs[lane]);
      probes->push_back({static_cast<uint32_t>(i + lane), xs[lane], ys[lane], z[lane],
                         ((faces >> lane) & 1) != 0});
    }
  }
  return culled + ProjectRange(s, v, t, whole, n, probes);
}
#else
int64_t ProjectSeeds(const FusionSeeds& seeds, const FusionView& view, const FusionTests& tests,
                     std::vector<FusionProbe>* probes) {
  return ProjectRange(seeds, view, tests, 0, seeds.size(), probes);
}
#endif

}  // namespace facemvs::internal
