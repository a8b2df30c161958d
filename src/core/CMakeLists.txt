facemvs_add_library(core
  SOURCES error.cc exif.cc file_util.cc camera.cc camera_json.cc process.cc landmarks_io.cc rigid.cc colmap_text_io.cc colmap_binary_io.cc transforms_io.cc mesh.cc obj_io.cc ply_io.cc gltf_io.cc
          image_io.cc dense_io.cc subject.cc undistort.cc kd_tree.cc logging.cc progress.cc run_record.cc interrupt.cc
  DEPS Eigen3::Eigen ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
target_include_directories(facemvs_core PUBLIC ${OpenCV_INCLUDE_DIRS})

facemvs_add_test(core camera SOURCES camera_test.cc DEPS facemvs_core)
facemvs_add_test(core exif SOURCES exif_test.cc DEPS facemvs_core)
facemvs_add_test(core colmap_io SOURCES colmap_io_test.cc DEPS facemvs_core)
facemvs_add_test(core mesh_io SOURCES mesh_io_test.cc DEPS facemvs_core)
facemvs_add_test(core camera_io SOURCES camera_io_test.cc DEPS facemvs_core)
facemvs_add_test(core subject SOURCES subject_test.cc DEPS facemvs_core)
facemvs_add_test(core point_grid SOURCES point_grid_test.cc DEPS facemvs_core)
facemvs_add_test(core kd_tree SOURCES kd_tree_test.cc DEPS facemvs_core)
facemvs_add_test(core rng SOURCES rng_test.cc DEPS facemvs_core)
facemvs_add_test(core image_io SOURCES image_io_test.cc DEPS facemvs_core LABELS robustness)
