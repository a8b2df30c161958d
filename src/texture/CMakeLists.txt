facemvs_add_library(texture
  SOURCES atlas.cc texture.cc
  DEPS facemvs_core
  PRIVATE_DEPS facemvs_render CGAL::CGAL OpenMP::OpenMP_CXX)

facemvs_add_test(texture texture SOURCES texture_test.cc
                 DEPS facemvs_texture facemvs_render facemvs_synth facemvs_eval facemvs_mvs facemvs_mesh
                 FILTER -Texture.SharedScanHeldOutViews LABELS slow TIMEOUT 1200 COST 55)
# The shared scan through depth, fuse, mesh and texture (about 4 min): with the regression runs.
facemvs_add_test_cases(texture scan_held_out OF texture FILTER Texture.SharedScanHeldOutViews
                       LABELS slow regression)
