facemvs_add_library(morph
  SOURCES morphable_model.cc fit.cc fit_stage.cc landmark_yaw.cc
  DEPS facemvs_core
  PRIVATE_DEPS ${HDF5_C_LIBRARIES} Ceres::ceres CGAL::CGAL OpenMP::OpenMP_CXX
    nlohmann_json::nlohmann_json)
target_include_directories(facemvs_morph PRIVATE ${HDF5_C_INCLUDE_DIRS})
target_compile_definitions(facemvs_morph PRIVATE
  FACEMVS_SOURCE_MODEL="${FACEMVS_SHIPPED_MODEL}"
  FACEMVS_INSTALLED_MODEL="${CMAKE_INSTALL_DATADIR}/facemvs/ict_face_light.h5")

facemvs_add_test(morph morphable_model SOURCES morphable_model_test.cc DEPS facemvs_morph)
facemvs_add_test(morph fit SOURCES fit_test.cc DEPS facemvs_morph Ceres::ceres CGAL::CGAL COST 95)
facemvs_add_test(morph fit_capture SOURCES fit_capture_test.cc
                 DEPS facemvs_morph facemvs_face facemvs_mvs facemvs_synth facemvs_eval
                 LABELS slow regression TIMEOUT 900)
if(FACEMVS_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_executable(fit_benchmark fit_benchmark.cc)
  target_link_libraries(fit_benchmark PRIVATE facemvs_morph benchmark::benchmark)
  target_compile_definitions(fit_benchmark PRIVATE FACEMVS_SHARED_DIR="${FACEMVS_SHARED_DIR}")
endif()
