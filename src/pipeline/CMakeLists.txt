facemvs_add_library(pipeline
  SOURCES versions.cc render_command.cc eval_command.cc camera_commands.cc demo.cc run.cc
    run_report.cc batch.cc slurm_scheduler.cc
  DEPS facemvs_core facemvs_render facemvs_morph facemvs_synth facemvs_eval facemvs_calib
       facemvs_sfm facemvs_face facemvs_mvs facemvs_mesh facemvs_texture facemvs_video
  PRIVATE_DEPS embree CGAL::CGAL ${HDF5_C_LIBRARIES})
target_include_directories(facemvs_pipeline PRIVATE ${HDF5_C_INCLUDE_DIRS})
# COST: seconds measured in CI, so that the longest tests start first.
facemvs_add_test(pipeline run SOURCES run_test.cc DEPS facemvs_pipeline facemvs_synth LABELS slow
                 TIMEOUT 1200 COST 160)
facemvs_add_test(pipeline eval SOURCES eval_command_test.cc DEPS facemvs_pipeline facemvs_synth LABELS eval TIMEOUT 300)
facemvs_add_test(pipeline video_run SOURCES video_run_test.cc DEPS facemvs_pipeline facemvs_synth
                 LABELS regression TIMEOUT 1200)
facemvs_add_test(pipeline import SOURCES import_test.cc DEPS facemvs_pipeline facemvs_synth)
facemvs_add_test(pipeline batch SOURCES batch_test.cc DEPS facemvs_pipeline LABELS robustness)
target_include_directories(pipeline_batch_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
facemvs_add_test(pipeline slurm_batch SOURCES slurm_batch_test.cc DEPS facemvs_pipeline facemvs_synth
                 LABELS slow slurm TIMEOUT 1200 COST 80)
facemvs_add_test(pipeline rig_run SOURCES rig_run_test.cc DEPS facemvs_pipeline facemvs_synth
                 LABELS slow regression TIMEOUT 1200)
