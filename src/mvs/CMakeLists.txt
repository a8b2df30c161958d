facemvs_add_library(mvs
  SOURCES plane_sweep.cc
  DEPS facemvs_core)

facemvs_add_test(mvs plane_sweep SOURCES plane_sweep_test.cc DEPS facemvs_mvs facemvs_render facemvs_synth)
