cmake_minimum_required(VERSION 3.18)
project(facemvs VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(FACEMVS_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(FACEMVS_BUILD_TESTS "Build the tests" ON)
option(FACEMVS_BUILD_BENCHMARKS "Build the benchmarks" ON)
option(FACEMVS_NATIVE "Vectorise hot loops for the build machine (-march=native)" ON)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(FacemvsHelpers)
include(FacemvsDependencies)

add_compile_options(-Wall -Wextra)
if(FACEMVS_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
# libFuzzer builds (clang only, scripts/fuzz.sh): every library instrumented for coverage.
option(FACEMVS_FUZZ "Build the fuzz targets with libFuzzer (needs clang)" OFF)
if(FACEMVS_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

# Version and git commit are recorded in every run.json.
execute_process(COMMAND git rev-parse --short HEAD
                WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
                OUTPUT_VARIABLE FACEMVS_GIT_COMMIT OUTPUT_STRIP_TRAILING_WHITESPACE
                ERROR_QUIET)
if(NOT FACEMVS_GIT_COMMIT)
  set(FACEMVS_GIT_COMMIT "unknown")
endif()
configure_file(cmake/version.h.in ${CMAKE_CURRENT_BINARY_DIR}/generated/facemvs/version.h @ONLY)

# Where tests find ../shared (read in place, never copied).
set(FACEMVS_SHARED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared" CACHE PATH "The shared data folder")
# The face model shipped with facemvs (ICT Face Model Light, MIT), installed beside the binary.
include(GNUInstallDirs)
set(FACEMVS_SHIPPED_MODEL "${CMAKE_CURRENT_SOURCE_DIR}/models/ict_face_light.h5")
find_program(FACEMVS_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)

if(FACEMVS_BUILD_TESTS)
  enable_testing()
endif()
# Test code only drives the libraries, which keep -O3: -O1 compiles it about 20 % faster.
set(FACEMVS_TEST_COMPILE_OPTIONS $<$<CONFIG:Release>:-O1>)

add_subdirectory(src)
add_subdirectory(apps)
install(TARGETS facemvs RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES models/ict_face_light.h5 models/ICT_FaceKit_LICENSE.txt
        DESTINATION ${CMAKE_INSTALL_DATADIR}/facemvs)
if(FACEMVS_BUILD_TESTS)
  add_subdirectory(tests)
endif()
