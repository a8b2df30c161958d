add_executable(facemvs main.cc)
