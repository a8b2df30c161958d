facemvs_add_library(texture
  SOURCES atlas.cc texture.cc
  DEPS facemvs_core
  PRIVATE_DEPS facemvs_render CGAL::CGAL OpenMP::OpenMP_CXX)

facemvs_add_test(texture texture SOURCES texture_test.cc
                 DEPS facemvs_texture facemvs_render facemvs_synth facemvs_eval facemvs_mvs facemvs_mesh
                 LABELS slow TIMEOUT 1200)
