// Rendering speed per view (Google Benchmark): Embree and OSMesa, the built-in head at
// 800x600, with and without distortion. Run build/src/render/render_benchmark.
#include <benchmark/benchmark.h>

#include <cmath>

#include "facemvs/render/renderer.h"
#include "facemvs/synth/procedural_head.h"

namespace facemvs {
namespace {

void BM_Render(benchmark::State& state) {
  static const TriangleMesh head = MakeProceduralHead();
  const auto type = static_cast<RendererType>(state.range(0));
  auto renderer = CreateRenderer(type, head);
  Intrinsics k;
  k.fx = k.fy = 400 / std::tan(20 * M_PI / 180);
  k.cx = 400, k.cy = 300;
  k.k1 = state.range(1) ? -0.1 : 0.0;
  const Camera camera =
      Camera::Create(state.range(1) ? CameraModel::kOpenCV : CameraModel::kPinhole, 800, 600, k);
  const Rigid3d cam_from_world =
      LookAt(Eigen::Vector3d(0.2, 0.05, 0.55), Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitY());
  for (auto _ : state) {
    benchmark::DoNotOptimize(renderer->Render(camera, cam_from_world));
  }
  state.SetLabel(RendererTypeName(type) + (state.range(1) ? " distorted" : " pinhole"));
  state.counters["Mpixel/s"] =
      benchmark::Counter(800.0 * 600 / 1e6, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Render)
    ->Args({0, 0})
    ->Args({0, 1})
    ->Args({1, 0})
    ->Args({1, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace facemvs

BENCHMARK_MAIN();
