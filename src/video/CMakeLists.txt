pkg_check_modules(LIBAV REQUIRED IMPORTED_TARGET libavformat libavcodec libavutil libswscale)

facemvs_add_library(video
  SOURCES video_io.cc keyframes.cc
  DEPS facemvs_core
  PRIVATE_DEPS facemvs_face facemvs_morph PkgConfig::LIBAV OpenMP::OpenMP_CXX)

facemvs_add_test(video video_io SOURCES video_io_test.cc DEPS facemvs_video LABELS robustness)
facemvs_add_test(video keyframes SOURCES keyframes_test.cc
                 DEPS facemvs_video facemvs_synth LABELS slow TIMEOUT 1200 COST 78)
