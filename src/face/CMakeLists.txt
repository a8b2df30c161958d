find_package(dlib REQUIRED)
facemvs_add_library(face
  SOURCES landmarks.cc masks.cc visual_hull.cc face_stage.cc camera_check.cc
  DEPS facemvs_core
  PRIVATE_DEPS facemvs_morph facemvs_render dlib::dlib Ceres::ceres)

facemvs_add_test(face face SOURCES face_test.cc DEPS facemvs_face facemvs_synth LABELS slow COST 82)

if(FACEMVS_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_executable(face_benchmark face_benchmark.cc)
  target_link_libraries(face_benchmark PRIVATE facemvs_face benchmark::benchmark)
endif()
facemvs_add_test(face camera_check SOURCES camera_check_test.cc DEPS facemvs_face LABELS robustness)
facemvs_add_test(face subject_mask SOURCES subject_mask_test.cc DEPS facemvs_face)
facemvs_add_test(face visual_hull SOURCES visual_hull_test.cc DEPS facemvs_face)
