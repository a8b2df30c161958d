facemvs_add_library(sfm
  SOURCES sfm.cc face_sfm.cc triangulate.cc matching.cc pair_selection.cc intake.cc
  DEPS facemvs_core facemvs_face
  PRIVATE_DEPS facemvs_morph Ceres::ceres)

facemvs_add_test(sfm sfm SOURCES sfm_test.cc DEPS facemvs_sfm facemvs_synth facemvs_eval
                 FILTER -CleanAndNoisy/SfmScan.*:Sfm.BuiltinHeadWithoutShared LABELS slow COST 180
                 TIMEOUT 1200)
facemvs_add_test(sfm face_sfm SOURCES face_sfm_test.cc
                 DEPS facemvs_sfm facemvs_face facemvs_mvs facemvs_synth facemvs_eval
                 FILTER -FaceSfm.*WhereColmapFails:FaceSfm.PerturbedLandmarks:FaceSfm.Realistic*
                 LABELS slow TIMEOUT 1200 COST 135)
# COLMAP's accuracy on 24-view captures (the scan clean and noisy, the built-in head), and the
# face-aware recovery on whole captures (a 3DMM identity, the scan, perturbed detections, 24
# realistic photos of the scan): 5 and 12 minutes, with the regression runs, so that the
# default run stays within its budget.
facemvs_add_test_cases(sfm sfm_accuracy OF sfm
                       FILTER CleanAndNoisy/SfmScan.*:Sfm.BuiltinHeadWithoutShared
                       LABELS slow regression TIMEOUT 1800)
facemvs_add_test_cases(sfm face_sfm_recovery OF face_sfm
                       FILTER FaceSfm.*WhereColmapFails:FaceSfm.PerturbedLandmarks:FaceSfm.Realistic*
                       LABELS slow regression TIMEOUT 2400)
facemvs_add_test(sfm face_sfm_costs SOURCES face_sfm_costs_test.cc DEPS Ceres::ceres)
facemvs_add_test(sfm matching SOURCES matching_test.cc DEPS facemvs_sfm)
facemvs_add_test(sfm triangulate SOURCES triangulate_test.cc DEPS facemvs_sfm facemvs_synth)
facemvs_add_test(sfm intake SOURCES intake_test.cc DEPS facemvs_sfm facemvs_face facemvs_synth)
facemvs_add_test(sfm pair_selection SOURCES pair_selection_test.cc DEPS facemvs_sfm facemvs_synth)
