facemvs_add_library(mvs
  SOURCES plane_sweep.cc depth_stage.cc fusion.cc
  DEPS facemvs_core)

facemvs_add_test(mvs plane_sweep SOURCES plane_sweep_test.cc DEPS facemvs_mvs facemvs_render facemvs_synth)
facemvs_add_test(mvs depth_stage SOURCES depth_stage_test.cc DEPS facemvs_mvs facemvs_synth facemvs_eval
                 LABELS slow)
