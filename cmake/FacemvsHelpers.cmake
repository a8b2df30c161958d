# Precompiled headers: the standard library, Eigen, OpenCV and nlohmann::json that nearly
# every file includes, parsed once per library instead of once per file (and once for all the
# tests). Off for a build that checks each file's own includes: -DFACEMVS_PCH=OFF.
option(FACEMVS_PCH "Precompile the headers most files include" ON)
set(FACEMVS_PCH_HEADERS
  <algorithm> <array> <cmath> <cstdint> <filesystem> <functional> <map> <memory> <set>
  <sstream> <string> <utility> <vector>
  <Eigen/Core> <Eigen/Geometry> <opencv2/core.hpp> <opencv2/imgproc.hpp> <nlohmann/json.hpp>)

# facemvs_add_library(NAME SOURCES ... DEPS ...): one CMake library per module.
function(facemvs_add_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(facemvs_${name} STATIC ${ARG_SOURCES})
  target_include_directories(facemvs_${name} PUBLIC
    ${PROJECT_SOURCE_DIR}/include ${PROJECT_BINARY_DIR}/generated)
  target_link_libraries(facemvs_${name} PUBLIC ${ARG_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  # Each library's own: its flags (OpenMP, CGAL's rounding mode) must match the header's.
  if(FACEMVS_PCH)
    target_precompile_headers(facemvs_${name} PRIVATE ${FACEMVS_PCH_HEADERS})
  endif()
endfunction()

# The tests' precompiled header, built once with the flags every test has and reused by all.
function(facemvs_test_pch_host)
  if(NOT FACEMVS_BUILD_TESTS OR NOT FACEMVS_PCH OR TARGET facemvs_test_pch)
    return()
  endif()
  file(WRITE ${PROJECT_BINARY_DIR}/generated/test_pch_host.cc "// The tests' precompiled header.\n")
  add_library(facemvs_test_pch OBJECT ${PROJECT_BINARY_DIR}/generated/test_pch_host.cc)
  target_link_libraries(facemvs_test_pch PRIVATE facemvs_core GTest::gtest)
  target_compile_options(facemvs_test_pch PRIVATE ${FACEMVS_TEST_COMPILE_OPTIONS})
  target_precompile_headers(facemvs_test_pch PRIVATE ${FACEMVS_PCH_HEADERS} <gtest/gtest.h>)
endfunction()

# Labels, timeout and a scratch folder of this build tree for test MODULE/NAME, so that builds,
# checkouts and parallel test runs never share scratch files.
function(facemvs_test_properties module name timeout)
  set(labels ${module} ${ARGN})
  if(NOT timeout)
    set(timeout 1200)  # generous: tests run two at a time, on machines up to 3x slower
  endif()
  set(scratch ${PROJECT_BINARY_DIR}/test_tmp/${module}_${name})
  file(MAKE_DIRECTORY ${scratch})
  set_tests_properties(${module}/${name} PROPERTIES LABELS "${labels}" TIMEOUT ${timeout}
    SKIP_RETURN_CODE 77 ENVIRONMENT "TMPDIR=${scratch}")
endfunction()

# facemvs_add_test(MODULE NAME SOURCES ... DEPS ... [LABELS ...] [FILTER gtest-filter]
# [COST seconds]): registers MODULE/NAME, so that `ctest -R core/` runs one module's tests.
# COST, a long test's measured seconds, makes `ctest -j` start it first instead of last.
function(facemvs_add_test module name)
  cmake_parse_arguments(ARG "" "TIMEOUT;FILTER;COST" "SOURCES;DEPS;LABELS" ${ARGN})
  if(NOT FACEMVS_BUILD_TESTS)
    return()
  endif()
  set(target ${module}_${name}_test)
  add_executable(${target} ${ARG_SOURCES})
  target_link_libraries(${target} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  target_include_directories(${target} PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  target_compile_options(${target} PRIVATE ${FACEMVS_TEST_COMPILE_OPTIONS})
  if(FACEMVS_PCH)
    facemvs_test_pch_host()
    target_precompile_headers(${target} REUSE_FROM facemvs_test_pch)
  endif()
  target_compile_definitions(${target} PRIVATE
    FACEMVS_SHARED_DIR="${FACEMVS_SHARED_DIR}"
    FACEMVS_MODEL_FILE="${FACEMVS_SHIPPED_MODEL}"
    FACEMVS_BINARY="$<TARGET_FILE:facemvs>"
    FACEMVS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(NOT ARG_FILTER)
    set(ARG_FILTER "*")
  endif()
  add_test(NAME ${module}/${name} COMMAND ${target} --gtest_filter=${ARG_FILTER})
  facemvs_test_properties(${module} ${name} "${ARG_TIMEOUT}" ${ARG_LABELS})
  if(ARG_COST)
    set_tests_properties(${module}/${name} PROPERTIES COST ${ARG_COST})
  endif()
endfunction()

# facemvs_add_test_cases(MODULE NAME OF OTHER FILTER gtest-filter [LABELS ...]): registers
# MODULE/NAME as the cases of MODULE/OTHER's executable that FILTER selects (a slow case
# labelled apart from its quick siblings).
function(facemvs_add_test_cases module name)
  cmake_parse_arguments(ARG "" "OF;FILTER;TIMEOUT" "LABELS" ${ARGN})
  if(NOT FACEMVS_BUILD_TESTS)
    return()
  endif()
  add_test(NAME ${module}/${name} COMMAND ${module}_${ARG_OF}_test --gtest_filter=${ARG_FILTER})
  facemvs_test_properties(${module} ${name} "${ARG_TIMEOUT}" ${ARG_LABELS})
endfunction()
