// Skin posterior speed on a 12-megapixel photo (issue 4 asks for <= 0.5 s on this machine), and
// the face search in a 12-megapixel photo without a face (what every photo of an object costs).
#include <benchmark/benchmark.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/face/landmarks.h"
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

// Argument 0: searched at full size and up-sampled once (as before issue 15); 1: the defaults
// (a copy of at most 1600 px, no up-sampling of photos this large).
void BM_FaceSearchWithoutFace12MP(benchmark::State& state) {
  cv::Mat image(3000, 4000, CV_8UC3);
  cv::RNG rng(3);
  cv::Mat low(30, 40, CV_8UC3);
  rng.fill(low, cv::RNG::UNIFORM, 0, 255);
  cv::resize(low, image, image.size(), 0, 0, cv::INTER_CUBIC);  // smooth shapes, no face
  LandmarkDetectorOptions o;
  if (state.range(0) == 0) o.detect_max_side_px = 100000, o.upsample_below_px = 100000;
  const LandmarkDetector detector(o);
  for (auto _ : state) benchmark::DoNotOptimize(detector.Detect(image));
}
BENCHMARK(BM_FaceSearchWithoutFace12MP)
    ->Arg(0)
    ->Arg(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace facemvs

BENCHMARK_MAIN();
