# Region bundle optimization (Ceres), region linking, mosaic rendering and trajectory error.
file(GLOB mgps_stitching_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(mgps_stitching ${mgps_stitching_sources})
target_link_libraries(mgps_stitching PUBLIC mgps_mapping Ceres::ceres OpenImageIO::OpenImageIO)
target_link_libraries(mgps PRIVATE mgps_stitching)
