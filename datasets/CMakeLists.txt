# Capture folders, the Micro-GPS layout, pose tables, TUM trajectories, the geo anchor and the
# features stage: every source of the module.
file(GLOB mgps_datasets_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(mgps_datasets ${mgps_datasets_sources})
target_link_libraries(mgps_datasets PUBLIC mgps_core PRIVATE nlohmann_json::nlohmann_json)
