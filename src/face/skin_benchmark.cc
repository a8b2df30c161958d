// Skin posterior speed on a 12-megapixel photo (issue 4 asks for <= 0.5 s on this machine).
#include <benchmark/benchmark.h>

#include <opencv2/core.hpp>

#include "facemvs/face/masks.h"

namespace facemvs {
namespace {

void BM_SkinPosterior12MP(benchmark::State& state) {
  cv::Mat image(3000, 4000, CV_8UC3);
  cv::randu(image, 0, 255);
  for (auto _ : state) benchmark::DoNotOptimize(SkinPosterior(image));
  state.counters["Mpixel/s"] = benchmark::Counter(12.0, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_SkinPosterior12MP)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace facemvs

BENCHMARK_MAIN();
