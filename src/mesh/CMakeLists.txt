facemvs_add_library(mesh
  SOURCES reconstruct.cc
  DEPS facemvs_core
  PRIVATE_DEPS CGAL::CGAL OpenMeshCore OpenMeshTools)

facemvs_add_test(mesh reconstruct SOURCES reconstruct_test.cc DEPS facemvs_mesh facemvs_eval facemvs_synth facemvs_mvs
                 FILTER -Reconstruct.SharedScanHeldOutViews LABELS slow TIMEOUT 1200)
# The shared scan through depth, fuse and mesh (6-8 min): with the regression runs.
facemvs_add_test_cases(mesh scan_held_out OF reconstruct FILTER Reconstruct.SharedScanHeldOutViews
                       LABELS slow regression TIMEOUT 1800)
# OpenMesh's VectorT is deliberately left uninitialised by its default constructor, which
# GCC 12 reports inside OpenMesh's own property arrays (not in our code).
set_source_files_properties(reconstruct.cc PROPERTIES COMPILE_OPTIONS "-Wno-maybe-uninitialized")
