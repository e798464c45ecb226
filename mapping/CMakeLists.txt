# Frame-to-frame matching, loop closure candidates (by footprint overlap and by appearance, with
# the localizer of mgps_database) and the match graph (docs/design.md section 2).
file(GLOB mgps_mapping_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(mgps_mapping ${mgps_mapping_sources})
# FLANN (and the lz4 it needs) for the frame matcher's kd-trees.
target_link_libraries(mgps_mapping PUBLIC mgps_datasets mgps_database PkgConfig::FLANN PkgConfig::LZ4)
target_link_libraries(mgps PRIVATE mgps_mapping)
