// The PatchMatch cost kernel: lane-samples per second (one lane-sample is one bilinear source
// sample of one pixel's patch), vectorised against plain C++.
#include <benchmark/benchmark.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "patch_match_kernel.h"

namespace facemvs::internal {
namespace {

struct KernelScene {
  cv::Mat ref, src;
  PmImage ref_view;
  std::unique_ptr<PmQuadImage> quads;
  KernelScene() : ref(600, 800, CV_32F), src(600, 800, CV_32F) {
    cv::RNG rng(3);
    rng.fill(ref, cv::RNG::UNIFORM, 0.0, 1.0);
    rng.fill(src, cv::RNG::UNIFORM, 0.0, 1.0);
    cv::GaussianBlur(ref, ref, cv::Size(0, 0), 1.0);
    cv::GaussianBlur(src, src, cv::Size(0, 0), 1.0);
    ref_view = {ref.ptr<float>(), ref.cols, ref.rows, static_cast<int>(ref.step1())};
    const PmImage src_view{src.ptr<float>(), src.cols, src.rows, static_cast<int>(src.step1())};
    quads = std::make_unique<PmQuadImage>(src_view);
  }
};

template <bool kVectorised>
void BM_EvaluatePatch(benchmark::State& state) {
  static KernelScene scene;
  const PmWindow window(static_cast<int>(state.range(0)), 2);
  PmSourceGeometry g{{0.98f, 0.02f, 6, -0.01f, 1.01f, 3, 0.00001f, 0.00002f, 1}, {1, 0.5f, 0.001f}};
  alignas(32) float m0[8], m1[8], m2[8], cost[8];
  for (int l = 0; l < 8; ++l) m0[l] = 0.0001f * l, m1[l] = -0.0001f * l, m2[l] = 0.01f;
  std::vector<PmPatch> patches(64);
  for (int i = 0; i < 64; ++i) {
    int xs[8];
    for (int l = 0; l < 8; ++l) xs[l] = 100 + 2 * l + 16 * i;
    BuildPatch(scene.ref_view, window, 0.1f, 100 + 5 * i, xs, 8, &patches[i]);
  }
  size_t i = 0;
  for (auto _ : state) {
    if (kVectorised) {
      EvaluatePatch(patches[i++ % 64], window, *scene.quads, g, m0, m1, m2, cost);
    } else {
      EvaluatePatchScalar(patches[i++ % 64], window, *scene.quads, g, m0, m1, m2, cost);
    }
    benchmark::DoNotOptimize(cost);
  }
  state.counters["lane_samples_per_s"] = benchmark::Counter(
      static_cast<double>(state.iterations()) * 8 * window.size(), benchmark::Counter::kIsRate);
}
BENCHMARK_TEMPLATE(BM_EvaluatePatch, true)->Arg(4)->Arg(5);
BENCHMARK_TEMPLATE(BM_EvaluatePatch, false)->Arg(5);

void BM_BuildPatch(benchmark::State& state) {
  static KernelScene scene;
  const PmWindow window(5, 2);
  PmPatch patch;
  int xs[8];
  for (int l = 0; l < 8; ++l) xs[l] = 100 + 2 * l;
  for (auto _ : state) {
    BuildPatch(scene.ref_view, window, 0.1f, 100, xs, 8, &patch);
    benchmark::DoNotOptimize(patch.var_r[0]);
  }
}
BENCHMARK(BM_BuildPatch);

}  // namespace
}  // namespace facemvs::internal

BENCHMARK_MAIN();
