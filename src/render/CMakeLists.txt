facemvs_add_library(render
  SOURCES renderer.cc ray_caster.cc embree_renderer.cc osmesa_renderer.cc
  DEPS facemvs_core
  PRIVATE_DEPS embree PkgConfig::OSMESA OpenMP::OpenMP_CXX)

facemvs_add_test(render renderer SOURCES renderer_test.cc DEPS facemvs_render facemvs_core)

if(FACEMVS_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_executable(render_benchmark renderer_benchmark.cc)
  target_link_libraries(render_benchmark PRIVATE facemvs_render facemvs_synth benchmark::benchmark)
endif()
