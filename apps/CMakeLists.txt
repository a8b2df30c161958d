add_subdirectory(facemvs)
