facemvs_add_library(morph
  SOURCES morphable_model.cc fit.cc
  DEPS facemvs_core
  PRIVATE_DEPS ${HDF5_C_LIBRARIES} Ceres::ceres CGAL::CGAL OpenMP::OpenMP_CXX)
target_include_directories(facemvs_morph PRIVATE ${HDF5_C_INCLUDE_DIRS})

facemvs_add_test(morph morphable_model SOURCES morphable_model_test.cc DEPS facemvs_morph)
facemvs_add_test(morph fit SOURCES fit_test.cc DEPS facemvs_morph Ceres::ceres CGAL::CGAL)
