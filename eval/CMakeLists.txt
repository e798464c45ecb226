file(GLOB mgps_eval_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(mgps_eval ${mgps_eval_sources})
target_link_libraries(mgps_eval PUBLIC mgps_datasets mgps_mapping mgps_stitching PRIVATE nlohmann_json::nlohmann_json)
target_link_libraries(mgps PRIVATE mgps_eval)
