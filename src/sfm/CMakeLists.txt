facemvs_add_library(sfm
  SOURCES sfm.cc
  DEPS facemvs_core)

facemvs_add_test(sfm sfm SOURCES sfm_test.cc DEPS facemvs_sfm facemvs_synth facemvs_eval
                 LABELS slow TIMEOUT 1200)
