facemvs_add_library(calib
  SOURCES calibration.cc
  DEPS facemvs_core)

facemvs_add_test(calib calibration SOURCES calibration_test.cc DEPS facemvs_calib facemvs_synth)
