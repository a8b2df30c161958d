# Integration tests of the facemvs binary.
# COST: seconds measured in CI, so that the longest tests start first.
facemvs_add_test(cli cli SOURCES cli_test.cc DEPS facemvs_core LABELS robustness COST 110)
facemvs_add_test(cli bad_input SOURCES bad_input_test.cc DEPS facemvs_core ${HDF5_C_LIBRARIES}
                 LABELS robustness TIMEOUT 900 COST 120)
target_include_directories(cli_bad_input_test PRIVATE ${HDF5_C_INCLUDE_DIRS})
add_test(NAME cli/install
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh ${PROJECT_BINARY_DIR}
                 ${PROJECT_BINARY_DIR}/test_tmp/cli_install)
set_tests_properties(cli/install PROPERTIES LABELS "cli" TIMEOUT 120)

if(FACEMVS_PYTHON)
  add_test(NAME eval/skimage_agreement
           COMMAND ${FACEMVS_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/skimage_agreement.py
                   $<TARGET_FILE:facemvs> ${FACEMVS_SHARED_DIR})
  file(MAKE_DIRECTORY ${PROJECT_BINARY_DIR}/test_tmp/eval_skimage_agreement)
  set_tests_properties(eval/skimage_agreement PROPERTIES LABELS "eval" SKIP_RETURN_CODE 77
                       TIMEOUT 300
                       ENVIRONMENT "TMPDIR=${PROJECT_BINARY_DIR}/test_tmp/eval_skimage_agreement")
  # Real photos with real cameras (../shared/real/buddha; skips when absent).
  add_test(NAME real/buddha
           COMMAND ${FACEMVS_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/real/buddha_test.py
                   $<TARGET_FILE:facemvs> ${FACEMVS_SHARED_DIR}
                   ${PROJECT_BINARY_DIR}/test_tmp/real_buddha)
  set_tests_properties(real/buddha PROPERTIES LABELS "real;slow;regression" SKIP_RETURN_CODE 77
                       TIMEOUT 1500)
  # The whole set, publisher's cameras and recovered ones (the real-photos issue's must-show 2).
  add_test(NAME real/buddha_recovered
           COMMAND ${FACEMVS_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/real/buddha_recovered_test.py
                   $<TARGET_FILE:facemvs> ${FACEMVS_SHARED_DIR}
                   ${PROJECT_BINARY_DIR}/test_tmp/real_buddha_recovered)
  set_tests_properties(real/buddha_recovered PROPERTIES LABELS "real;slow;regression"
                       SKIP_RETURN_CODE 77 TIMEOUT 3600)
endif()

# Real clients read the outputs: trimesh (PyPI) and the Khronos glTF validator (npm), both
# installed into .tools/ by scripts/setup.sh.
add_test(NAME texture/clients
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/clients/run_clients_test.sh $<TARGET_FILE:facemvs>
                 ${PROJECT_SOURCE_DIR}/.tools ${PROJECT_BINARY_DIR}/test_tmp/texture_clients)
set_tests_properties(texture/clients PROPERTIES LABELS "texture" TIMEOUT 300)

# Fuzz targets (tests/fuzz/fuzz_targets.cc, compiled once; fuzz_entry.cc names each one's
# reader). With FACEMVS_FUZZ (clang, scripts/fuzz.sh) they are libFuzzer binaries; otherwise
# each replays its seed corpus and past crashes as a test.
set(FACEMVS_FUZZ_TARGETS colmap_text colmap_binary transforms ply obj image dense exif)
add_library(facemvs_fuzz_feed STATIC fuzz/fuzz_targets.cc)
target_link_libraries(facemvs_fuzz_feed PUBLIC facemvs_core PRIVATE nlohmann_json::nlohmann_json)
if(NOT FACEMVS_FUZZ)
  add_library(facemvs_fuzz_replay STATIC fuzz/replay_main.cc)
endif()
foreach(target ${FACEMVS_FUZZ_TARGETS})
  add_executable(fuzz_${target} fuzz/fuzz_entry.cc)
  if(FACEMVS_FUZZ)
    target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  else()
    target_link_libraries(fuzz_${target} PRIVATE facemvs_fuzz_replay)
    add_test(NAME fuzz/${target}
             COMMAND fuzz_${target} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus/${target})
    set_tests_properties(fuzz/${target} PROPERTIES LABELS "robustness" TIMEOUT 120)
  endif()
  target_compile_definitions(fuzz_${target} PRIVATE FACEMVS_FUZZ_TARGET="${target}")
  target_link_libraries(fuzz_${target} PRIVATE facemvs_fuzz_feed)
endforeach()
