facemvs_add_library(sfm
  SOURCES sfm.cc face_sfm.cc triangulate.cc matching.cc intake.cc
  DEPS facemvs_core facemvs_face
  PRIVATE_DEPS facemvs_morph Ceres::ceres)

facemvs_add_test(sfm sfm SOURCES sfm_test.cc DEPS facemvs_sfm facemvs_synth facemvs_eval
                 LABELS slow TIMEOUT 1200)
facemvs_add_test(sfm face_sfm SOURCES face_sfm_test.cc
                 DEPS facemvs_sfm facemvs_face facemvs_mvs facemvs_synth facemvs_eval
                 LABELS slow TIMEOUT 1200)
facemvs_add_test(sfm triangulate SOURCES triangulate_test.cc DEPS facemvs_sfm facemvs_synth)
facemvs_add_test(sfm intake SOURCES intake_test.cc DEPS facemvs_sfm facemvs_face facemvs_synth)
