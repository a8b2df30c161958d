// Time of the 3DMM fit for 50 000 fused points and 100 identity + 57 expression coefficients
// (issue 6 asks for <= 3 s on this machine), with and without the non-rigid refinement.
#include <benchmark/benchmark.h>

#include <cstdio>

#include "facemvs/core/file_util.h"
#include "fit_scene.h"

namespace facemvs {
namespace {

const MorphableModel* Model() {
  static const MorphableModel* model = [] {
    const std::string path = ShippedModelPath();
    return FileExists(path) ? new MorphableModel(LoadMorphableModel(path)) : nullptr;
  }();
  return model;
}

void BM_Fit50kPoints(benchmark::State& state) {
  if (!Model()) {
    state.SkipWithError("the shipped face model (models/ict_face_light.h5) was not found");
    return;
  }
  // 0.89 mm spacing gives about 50 000 points on the face region after the 20 % hole.
  internal::Scene scene = internal::MakeScene(*Model(), 1.0, 5, 0, 0.00089);
  FitOptions o;
  o.nonrigid = state.range(0) != 0;
  o.max_points = 50000;
  for (auto _ : state) benchmark::DoNotOptimize(FitMorphableModel(*Model(), scene.input, o));
  state.counters["points"] = static_cast<double>(scene.input.points.vertices.size());
}
BENCHMARK(BM_Fit50kPoints)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime()
    ->Iterations(3);

}  // namespace
}  // namespace facemvs

BENCHMARK_MAIN();
