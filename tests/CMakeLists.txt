# Integration tests of the facemvs binary.
facemvs_add_test(cli cli SOURCES cli_test.cc DEPS facemvs_core LABELS robustness)
facemvs_add_test(cli bad_input SOURCES bad_input_test.cc DEPS facemvs_core ${HDF5_C_LIBRARIES}
                 LABELS robustness TIMEOUT 900)
target_include_directories(cli_bad_input_test PRIVATE ${HDF5_C_INCLUDE_DIRS})

if(FACEMVS_PYTHON)
  add_test(NAME eval/skimage_agreement
           COMMAND ${FACEMVS_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/skimage_agreement.py
                   $<TARGET_FILE:facemvs> ${FACEMVS_SHARED_DIR})
  file(MAKE_DIRECTORY ${PROJECT_BINARY_DIR}/test_tmp/eval_skimage_agreement)
  set_tests_properties(eval/skimage_agreement PROPERTIES LABELS "eval" SKIP_RETURN_CODE 77
                       TIMEOUT 300
                       ENVIRONMENT "TMPDIR=${PROJECT_BINARY_DIR}/test_tmp/eval_skimage_agreement")
endif()

# Real clients read the outputs: trimesh (PyPI) and the Khronos glTF validator (npm), both
# installed into .tools/ by scripts/setup.sh.
add_test(NAME texture/clients
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/clients/run_clients_test.sh $<TARGET_FILE:facemvs>
                 ${PROJECT_SOURCE_DIR}/.tools ${PROJECT_BINARY_DIR}/test_tmp/texture_clients)
set_tests_properties(texture/clients PROPERTIES LABELS "texture" TIMEOUT 300)
