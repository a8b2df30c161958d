facemvs_add_library(render
  SOURCES renderer.cc ray_caster.cc embree_renderer.cc osmesa_renderer.cc
  DEPS facemvs_core
  PRIVATE_DEPS embree PkgConfig::OSMESA OpenMP::OpenMP_CXX)

facemvs_add_test(render renderer SOURCES renderer_test.cc DEPS facemvs_render facemvs_core)
