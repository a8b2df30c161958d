find_package(CLI11 REQUIRED CONFIG)
add_executable(facemvs main.cc)
target_link_libraries(facemvs PRIVATE facemvs_pipeline facemvs_video facemvs_calib facemvs_sfm
                      facemvs_face facemvs_mvs facemvs_morph facemvs_mesh facemvs_texture
                      CLI11::CLI11 glog::glog)
set_target_properties(facemvs PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
