add_library(mgps_core
  binary_io.cc
  csv.cc
  deblur.cc
  camera.cc
  error.cc
  features.cc
  folder_lock.cc
  image_io.cc
  log.cc
  matching.cc
  options.cc
  png_reader.cc
  pose_error.cc
  progress.cc
  rigid2.cc
  rigid_fit.cc
  sift_scale_space.cc
)
target_include_directories(mgps_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mgps_core PUBLIC Eigen3::Eigen ${OpenCV_LIBS} Threads::Threads PkgConfig::LIBDEFLATE)
target_include_directories(mgps_core SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
