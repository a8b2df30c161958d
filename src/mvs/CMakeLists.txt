facemvs_add_library(mvs
  SOURCES plane_sweep.cc sweep_kernel.cc patch_match.cc patch_match_kernel.cc view_alignment.cc
          photometric_refinement.cc depth_stage.cc fusion.cc fusion_kernel.cc
  DEPS facemvs_core
  PRIVATE_DEPS Ceres::ceres)
# The sweep's inner loop is most of the run time: let the compiler vectorise it for the
# machine it is built on (the build always happens where it runs: scripts/setup.sh). Only this
# file: Eigen's fixed-size vectorisable types (Quaterniond) must have one alignment across
# the translation units that share them, and this file passes none of them around.
set_source_files_properties(sweep_kernel.cc patch_match_kernel.cc PROPERTIES COMPILE_OPTIONS
  "-O3;-fno-math-errno;-fno-trapping-math;$<$<BOOL:${FACEMVS_NATIVE}>:-march=native>"
  SKIP_PRECOMPILE_HEADERS ON)  # the library's header is built for the generic target
# Fusion's kernel gives the same bits as its plain twin: no fused multiply-add.
set_source_files_properties(fusion_kernel.cc PROPERTIES COMPILE_OPTIONS
  "-O3;-ffp-contract=off;$<$<BOOL:${FACEMVS_NATIVE}>:-march=native>" SKIP_PRECOMPILE_HEADERS ON)

facemvs_add_test(mvs plane_sweep SOURCES plane_sweep_test.cc DEPS facemvs_mvs facemvs_render facemvs_synth)
facemvs_add_test(mvs patch_match SOURCES patch_match_test.cc DEPS facemvs_mvs facemvs_render)
facemvs_add_test(mvs view_alignment SOURCES view_alignment_test.cc DEPS facemvs_mvs)
facemvs_add_test(mvs fusion SOURCES fusion_test.cc fusion_kernel_test.cc
                 DEPS facemvs_mvs facemvs_render)
facemvs_add_test(mvs photometric_refinement SOURCES photometric_refinement_test.cc
  DEPS facemvs_mvs facemvs_render)
facemvs_add_test(mvs depth_stage SOURCES depth_stage_test.cc DEPS facemvs_mvs facemvs_synth facemvs_eval
                 LABELS slow COST 44)
# Regression runs (label "regression"): outside the default test command, `ctest -L regression`.
facemvs_add_test(mvs dense_scan SOURCES dense_scan_test.cc DEPS facemvs_mvs facemvs_synth facemvs_eval
                 LABELS slow regression TIMEOUT 900)

if(FACEMVS_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_executable(patch_match_benchmark patch_match_benchmark.cc)
  target_link_libraries(patch_match_benchmark PRIVATE facemvs_mvs benchmark::benchmark)
  set_source_files_properties(patch_match_benchmark.cc PROPERTIES COMPILE_OPTIONS
    "-O3;$<$<BOOL:${FACEMVS_NATIVE}>:-march=native>")
endif()
