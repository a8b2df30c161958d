#include "sweep_kernel.h"

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>

#include "facemvs/core/error.h"

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define FACEMVS_SWEEP_AVX2 1
#endif

namespace facemvs::internal {
namespace {

// Output rows per strip: with a 9x9 window the 8 halo rows cost 17 %, and the per-strip
// buffers of 6 sources at 1600 columns stay within the 2 MB L2 of this machine's cores.
constexpr int kStripRows = 48;
constexpr float kNoMatch = 2.0f;

// Samples the source along one reference row at per-pixel inverse depth: j is the bilinear
// (centred) intensity, v is 1 where the sample lies inside the source image.
void WarpRow(const SweepSource& s, int y, int x_begin, int n, const float* __restrict inverse_depth,
             float* __restrict j, float* __restrict v) {
  const Eigen::Vector3d start = s.m * Eigen::Vector3d(x_begin, y, 1);
  const float a0 = static_cast<float>(start.x()), a1 = static_cast<float>(start.y()),
              a2 = static_cast<float>(start.z());
  const float d0 = static_cast<float>(s.m(0, 0)), d1 = static_cast<float>(s.m(1, 0)),
              d2 = static_cast<float>(s.m(2, 0));
  const float b0 = static_cast<float>(s.b.x()), b1 = static_cast<float>(s.b.y()),
              b2 = static_cast<float>(s.b.z());
  const float* data = s.gray.ptr<float>();
  const int stride = static_cast<int>(s.gray.step1());
  const float x_max = static_cast<float>(s.gray.cols - 1), y_max = static_cast<float>(s.gray.rows - 1);
  const int ix_max = s.gray.cols - 2, iy_max = s.gray.rows - 2;
  int i = 0;
#ifdef FACEMVS_SWEEP_AVX2
  // Eight pixels at a time with gathers; GCC 12 does not vectorise the scalar loop below.
  {
    const __m256 lane = _mm256_setr_ps(0, 1, 2, 3, 4, 5, 6, 7);
    const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.0f);
    const __m256 vx_max = _mm256_set1_ps(x_max), vy_max = _mm256_set1_ps(y_max);
    const __m256i vix_max = _mm256_set1_epi32(ix_max), viy_max = _mm256_set1_epi32(iy_max);
    const __m256i vstride = _mm256_set1_epi32(stride), vone = _mm256_set1_epi32(1);
    for (; i + 8 <= n; i += 8) {
      const __m256 fi = _mm256_add_ps(_mm256_set1_ps(static_cast<float>(i)), lane);
      const __m256 w = _mm256_loadu_ps(inverse_depth + i);
      const __m256 u0 = _mm256_fmadd_ps(w, _mm256_set1_ps(b0), _mm256_fmadd_ps(fi, _mm256_set1_ps(d0), _mm256_set1_ps(a0)));
      const __m256 u1 = _mm256_fmadd_ps(w, _mm256_set1_ps(b1), _mm256_fmadd_ps(fi, _mm256_set1_ps(d1), _mm256_set1_ps(a1)));
      const __m256 u2 = _mm256_fmadd_ps(w, _mm256_set1_ps(b2), _mm256_fmadd_ps(fi, _mm256_set1_ps(d2), _mm256_set1_ps(a2)));
      const __m256 inv = _mm256_div_ps(one, u2);
      const __m256 sx = _mm256_mul_ps(u0, inv), sy = _mm256_mul_ps(u1, inv);
      __m256 ok = _mm256_cmp_ps(u2, _mm256_set1_ps(1e-6f), _CMP_GT_OQ);
      ok = _mm256_and_ps(ok, _mm256_cmp_ps(sx, zero, _CMP_GE_OQ));
      ok = _mm256_and_ps(ok, _mm256_cmp_ps(sy, zero, _CMP_GE_OQ));
      ok = _mm256_and_ps(ok, _mm256_cmp_ps(sx, vx_max, _CMP_LE_OQ));
      ok = _mm256_and_ps(ok, _mm256_cmp_ps(sy, vy_max, _CMP_LE_OQ));
      const __m256 cx = _mm256_and_ps(sx, ok), cy = _mm256_and_ps(sy, ok);
      const __m256i ix = _mm256_min_epi32(_mm256_cvttps_epi32(cx), vix_max);
      const __m256i iy = _mm256_min_epi32(_mm256_cvttps_epi32(cy), viy_max);
      const __m256 fx = _mm256_sub_ps(cx, _mm256_cvtepi32_ps(ix));
      const __m256 fy = _mm256_sub_ps(cy, _mm256_cvtepi32_ps(iy));
      const __m256i idx = _mm256_add_epi32(_mm256_mullo_epi32(iy, vstride), ix);
      const __m256 p00 = _mm256_i32gather_ps(data, idx, 4);
      const __m256 p01 = _mm256_i32gather_ps(data, _mm256_add_epi32(idx, vone), 4);
      const __m256i idx1 = _mm256_add_epi32(idx, vstride);
      const __m256 p10 = _mm256_i32gather_ps(data, idx1, 4);
      const __m256 p11 = _mm256_i32gather_ps(data, _mm256_add_epi32(idx1, vone), 4);
      const __m256 top = _mm256_fmadd_ps(fx, _mm256_sub_ps(p01, p00), p00);
      const __m256 bottom = _mm256_fmadd_ps(fx, _mm256_sub_ps(p11, p10), p10);
      const __m256 value = _mm256_fmadd_ps(fy, _mm256_sub_ps(bottom, top), top);
      _mm256_storeu_ps(j + i, _mm256_and_ps(value, ok));
      _mm256_storeu_ps(v + i, _mm256_and_ps(one, ok));
    }
  }
#endif
  for (; i < n; ++i) {
    const float w = inverse_depth[i];
    const float fi = static_cast<float>(i);
    const float u0 = a0 + fi * d0 + w * b0, u1 = a1 + fi * d1 + w * b1, u2 = a2 + fi * d2 + w * b2;
    const float inv = 1.0f / u2;
    const float sx = u0 * inv, sy = u1 * inv;
    // Bitwise & keeps the loop free of branches, so it vectorises (with gathers).
    const bool ok = (u2 > 1e-6f) & (sx >= 0) & (sy >= 0) & (sx <= x_max) & (sy <= y_max);
    const float cx = ok ? sx : 0, cy = ok ? sy : 0;
    const int tx = static_cast<int>(cx), ty = static_cast<int>(cy);
    const int ix = tx < ix_max ? tx : ix_max, iy = ty < iy_max ? ty : iy_max;
    const float fx = cx - ix, fy = cy - iy;
    const float* p = data + iy * stride + ix;
    const float top = p[0] + fx * (p[1] - p[0]);
    const float bottom = p[stride] + fx * (p[stride + 1] - p[stride]);
    const float okf = static_cast<float>(ok);
    j[i] = okf * (top + fy * (bottom - top));
    v[i] = okf;
  }
}

// sums += sign * values, in double: running sums that add and later subtract the same
// values then do not drift.
void Accumulate(double sign, const float* __restrict values, int n, double* __restrict sums) {
  for (int i = 0; i < n; ++i) sums[i] += sign * static_cast<double>(values[i]);
}

void Products(const float* __restrict ref, const float* __restrict j, int n, float* __restrict jj,
              float* __restrict ij) {
  for (int i = 0; i < n; ++i) {
    jj[i] = j[i] * j[i];
    ij[i] = ref[i] * j[i];
  }
}

struct StripBuffers {
  int n_in = 0, n_out = 0, rows = 0, window = 0;
  std::vector<float> ring;      // window rows x 4 arrays (j, jj, ij, v) x n_in
  std::vector<double> columns;  // 4 x n_in column sums over the ring
  std::vector<double> row_sums; // 4 x n_out window sums of one output row
  std::vector<float> inverse_depth;

  StripBuffers(int n_in_, int n_out_, int rows_, int window_)
      : n_in(n_in_), n_out(n_out_), rows(rows_), window(window_),
        ring(static_cast<size_t>(window_) * 4 * n_in_), columns(4 * n_in_),
        row_sums(4 * n_out_), inverse_depth(n_in_) {}
  float* Ring(int slot, int a) { return ring.data() + (static_cast<size_t>(slot) * 4 + a) * n_in; }
  double* Column(int a) { return columns.data() + static_cast<size_t>(a) * n_in; }
};

// Costs of one hypothesis against one source for output rows [y0, y1) and columns
// [x0, x0 + n_out), written row-major into `cost`.
void SourceCosts(const SweepInput& in, const SweepSource& s, double offset, int y0, int y1, int x0,
                 StripBuffers* buf, float* cost) {
  const int r = in.window / 2, w = in.window;
  const int n_in = buf->n_in, n_out = buf->n_out;
  const int x_in = x0 - r;
  const double n = static_cast<double>(w) * w, inv_n = 1.0 / n;
  std::fill(buf->columns.begin(), buf->columns.end(), 0.0);
  double* cj = buf->Column(0);
  double* cjj = buf->Column(1);
  double* cij = buf->Column(2);
  double* cv = buf->Column(3);
  for (int yy = y0 - r; yy < y1 + r; ++yy) {
    const int k = yy - (y0 - r);
    const int slot = k % w;
    float* j = buf->Ring(slot, 0);
    float* jj = buf->Ring(slot, 1);
    float* ij = buf->Ring(slot, 2);
    float* v = buf->Ring(slot, 3);
    if (k >= w) {
      Accumulate(-1.0, j, n_in, cj);
      Accumulate(-1.0, jj, n_in, cjj);
      Accumulate(-1.0, ij, n_in, cij);
      Accumulate(-1.0, v, n_in, cv);
    }
    float* wv = buf->inverse_depth.data();
    const float fo = static_cast<float>(offset);
    if (in.base_inverse_depth.empty()) {
      std::fill(wv, wv + n_in, fo);
    } else {
      const float* base = in.base_inverse_depth.ptr<float>(yy) + x_in;
      for (int i = 0; i < n_in; ++i) wv[i] = base[i] + fo;
    }
    WarpRow(s, yy, x_in, n_in, wv, j, v);
    const float* ref = in.ref.ptr<float>(yy) + x_in;
    Products(ref, j, n_in, jj, ij);
    Accumulate(1.0, j, n_in, cj);
    Accumulate(1.0, jj, n_in, cjj);
    Accumulate(1.0, ij, n_in, cij);
    Accumulate(1.0, v, n_in, cv);
    if (yy < y0 + r) continue;
    // The window centred on row yc is complete: horizontal running sums, then ZNCC.
    const int yc = yy - r;
    double* hj = buf->row_sums.data();
    double* hjj = hj + n_out;
    double* hij = hjj + n_out;
    double* hv = hij + n_out;
    double sj = 0, sjj = 0, sij = 0, sv = 0;
    for (int i = 0; i < w - 1; ++i) {
      sj += cj[i], sjj += cjj[i], sij += cij[i], sv += cv[i];
    }
    for (int i = 0; i < n_out; ++i) {
      const int in_i = i + w - 1;
      sj += cj[in_i], sjj += cjj[in_i], sij += cij[in_i], sv += cv[in_i];
      hj[i] = sj, hjj[i] = sjj, hij[i] = sij, hv[i] = sv;
      sj -= cj[i], sjj -= cjj[i], sij -= cij[i], sv -= cv[i];
    }
    const float* mean_i = in.ref_mean.ptr<float>(yc) + x0;
    const float* var_i = in.ref_var.ptr<float>(yc) + x0;
    float* out = cost + static_cast<size_t>(yc - y0) * n_out;
    for (int i = 0; i < n_out; ++i) {
      const double mj = hj[i] * inv_n;
      const double var_j = hjj[i] * inv_n - mj * mj;
      const double cov = hij[i] * inv_n - mean_i[i] * mj;
      const double product = var_i[i] * var_j;
      const double zncc = cov / std::sqrt(product > 1e-20 ? product : 1e-20);
      const bool ok = (hv[i] > n - 0.5) & (var_j > 1e-8);
      const double c = 1.0 - zncc;
      out[i] = ok ? static_cast<float>(c < 0 ? 0 : (c > 2 ? 2 : c)) : kNoMatch;
    }
  }
}

void SweepStrip(const SweepInput& in, int y0, int y1, SweepOutput* out, double* evaluations) {
  const int r = in.window / 2;
  const int width = in.ref.cols;
  // Columns that hold an active pixel in these rows.
  int x_begin = width - r, x_end = r;
  for (int y = y0; y < y1; ++y) {
    const uchar* a = in.active.empty() ? nullptr : in.active.ptr<uchar>(y);
    for (int x = r; x < width - r; ++x) {
      if (a && !a[x]) continue;
      x_begin = std::min(x_begin, x);
      x_end = std::max(x_end, x + 1);
    }
  }
  if (x_begin >= x_end) return;
  const int n_out = x_end - x_begin, rows = y1 - y0;
  const size_t area = static_cast<size_t>(n_out) * rows;
  const int num_sources = static_cast<int>(in.sources.size());
  const int k = std::min(in.best_k, num_sources);
  StripBuffers buf(n_out + 2 * r, n_out, rows, in.window);
  std::vector<float> costs(area * num_sources), best_k(area * k), tmp(area);
  std::vector<float> best_cost(area, 1e9f), before(area, kNoMatch), after(area, kNoMatch),
      previous(area, kNoMatch), aggregated(area);
  std::vector<int> best(area, -1);
  for (int h = 0; h < in.num_hypotheses; ++h) {
    for (int s = 0; s < num_sources; ++s) {
      SourceCosts(in, in.sources[s], in.offsets[h], y0, y1, x_begin, &buf, costs.data() + area * s);
    }
    // The mean of the k smallest costs: an insertion network, vectorised across pixels.
    std::fill(best_k.begin(), best_k.end(), kNoMatch);
    for (int s = 0; s < num_sources; ++s) {
      std::copy_n(costs.data() + area * s, area, tmp.data());
      for (int q = 0; q < k; ++q) {
        float* a = best_k.data() + area * q;
        for (size_t i = 0; i < area; ++i) {
          const float lo = std::min(a[i], tmp[i]);
          tmp[i] = std::max(a[i], tmp[i]);
          a[i] = lo;
        }
      }
    }
    std::fill(aggregated.begin(), aggregated.end(), 0.0f);
    for (int q = 0; q < k; ++q) {
      const float* a = best_k.data() + area * q;
      for (size_t i = 0; i < area; ++i) aggregated[i] += a[i];
    }
    const float inv_k = 1.0f / k;
    for (size_t i = 0; i < area; ++i) {
      const float c = aggregated[i] * inv_k;
      if (h > 0 && best[i] == h - 1) after[i] = c;
      if (c < best_cost[i]) {
        best_cost[i] = c;
        best[i] = h;
        before[i] = h > 0 ? previous[i] : kNoMatch;
        after[i] = kNoMatch;
      }
      previous[i] = c;
    }
  }
  for (int y = y0; y < y1; ++y) {
    const uchar* a = in.active.empty() ? nullptr : in.active.ptr<uchar>(y);
    const size_t row = static_cast<size_t>(y - y0) * n_out;
    for (int i = 0; i < n_out; ++i) {
      const int x = x_begin + i;
      if (a && !a[x]) continue;
      out->best.at<int>(y, x) = best[row + i];
      out->cost.at<float>(y, x) = best_cost[row + i];
      out->cost_before.at<float>(y, x) = before[row + i];
      out->cost_after.at<float>(y, x) = after[row + i];
    }
  }
  *evaluations = static_cast<double>(area) * in.num_hypotheses * num_sources;
}

}  // namespace

SweepOutput Sweep(const SweepInput& in) {
  FACEMVS_CHECK(in.window % 2 == 1 && in.window >= 3);
  FACEMVS_CHECK(!in.sources.empty() && in.best_k >= 1);
  FACEMVS_CHECK(static_cast<int>(in.offsets.size()) == in.num_hypotheses);
  FACEMVS_CHECK(in.ref.type() == CV_32F && in.ref_mean.size() == in.ref.size() &&
                in.ref_var.size() == in.ref.size());
  FACEMVS_CHECK(in.active.empty() || in.active.size() == in.ref.size());
  FACEMVS_CHECK(in.base_inverse_depth.empty() || in.base_inverse_depth.size() == in.ref.size());
  for (const SweepSource& s : in.sources) {
    FACEMVS_CHECK(s.gray.type() == CV_32F && s.gray.cols >= 2 && s.gray.rows >= 2);
  }
  const cv::Size size = in.ref.size();
  SweepOutput out;
  out.best = cv::Mat(size, CV_32S, cv::Scalar(-1));
  out.cost = cv::Mat(size, CV_32F, cv::Scalar(kNoMatch));
  out.cost_before = cv::Mat(size, CV_32F, cv::Scalar(kNoMatch));
  out.cost_after = cv::Mat(size, CV_32F, cv::Scalar(kNoMatch));
  const int r = in.window / 2;
  const int first = r, last = size.height - r;  // rows whose window lies inside the image
  if (last <= first || size.width <= 2 * r) return out;
  const int num_strips = (last - first + kStripRows - 1) / kStripRows;
  std::vector<double> evaluations(num_strips, 0.0);
  cv::parallel_for_(cv::Range(0, num_strips), [&](const cv::Range& range) {
    for (int strip = range.start; strip < range.end; ++strip) {
      const int y0 = first + strip * kStripRows, y1 = std::min(last, y0 + kStripRows);
      SweepStrip(in, y0, y1, &out, &evaluations[strip]);
    }
  }, num_strips);
  for (double e : evaluations) out.evaluations += e;
  return out;
}

}  // namespace facemvs::internal
