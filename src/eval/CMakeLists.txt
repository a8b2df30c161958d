facemvs_add_library(eval
  SOURCES image_metrics.cc geometry_metrics.cc camera_metrics.cc report.cc
  DEPS facemvs_core facemvs_render
  PRIVATE_DEPS CGAL::CGAL OpenMP::OpenMP_CXX)

facemvs_add_test(eval image_metrics SOURCES image_metrics_test.cc DEPS facemvs_eval)
facemvs_add_test(eval geometry_metrics SOURCES geometry_metrics_test.cc DEPS facemvs_eval facemvs_synth
                 COST 57)
facemvs_add_test(eval report SOURCES report_test.cc DEPS facemvs_eval)
