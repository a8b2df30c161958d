facemvs_add_library(morph
  SOURCES morphable_model.cc
  DEPS facemvs_core
  PRIVATE_DEPS ${HDF5_C_LIBRARIES})
target_include_directories(facemvs_morph PRIVATE ${HDF5_C_INCLUDE_DIRS})

facemvs_add_test(morph morphable_model SOURCES morphable_model_test.cc DEPS facemvs_morph)
