facemvs_add_library(synth
  SOURCES synth.cc photo.cc procedural_head.cc model_subject.cc video.cc
  DEPS facemvs_core facemvs_render facemvs_morph facemvs_video
  PRIVATE_DEPS OpenMP::OpenMP_CXX)

facemvs_add_test(synth synth SOURCES synth_test.cc DEPS facemvs_synth)
