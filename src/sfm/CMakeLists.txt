facemvs_add_library(sfm
  SOURCES sfm.cc face_sfm.cc triangulate.cc matching.cc intake.cc
  DEPS facemvs_core facemvs_face
  PRIVATE_DEPS facemvs_morph Ceres::ceres)

facemvs_add_test(sfm sfm SOURCES sfm_test.cc DEPS facemvs_sfm facemvs_synth facemvs_eval
                 FILTER -CleanAndNoisy/SfmScan.* LABELS slow TIMEOUT 1200)
facemvs_add_test(sfm face_sfm SOURCES face_sfm_test.cc
                 DEPS facemvs_sfm facemvs_face facemvs_mvs facemvs_synth facemvs_eval
                 FILTER -FaceSfm.SharedScanWhereColmapFails:FaceSfm.PerturbedLandmarks
                 LABELS slow TIMEOUT 1200)
# The shared scan's captures and the perturbed detections (about 3 and 5 min): with the
# regression runs, so that the default run stays within its budget.
facemvs_add_test_cases(sfm sfm_scan OF sfm FILTER CleanAndNoisy/SfmScan.*
                       LABELS slow regression TIMEOUT 1200)
facemvs_add_test_cases(sfm face_sfm_scan OF face_sfm
                       FILTER FaceSfm.SharedScanWhereColmapFails:FaceSfm.PerturbedLandmarks
                       LABELS slow regression TIMEOUT 1800)
facemvs_add_test(sfm triangulate SOURCES triangulate_test.cc DEPS facemvs_sfm facemvs_synth)
facemvs_add_test(sfm intake SOURCES intake_test.cc DEPS facemvs_sfm facemvs_face facemvs_synth)
