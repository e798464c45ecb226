# What is not the data model: the synthetic ground (procedural textures, photo grounds, wear),
# the camera and its effects, sessions and the hard day (docs/synthetic.md), and the robot that
# follows a path on mgps fixes (docs/tracking.md; it uses the tracker of mgps_database, and the
# mosaic renderer of mgps_stitching for its figure). Only the
# mgps program, the tests and the benchmarks use it; no library of the pipeline does
# (docs/design.md section 2).
file(GLOB mgps_simulation_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(mgps_simulation ${mgps_simulation_sources})
target_link_libraries(mgps_simulation PUBLIC mgps_datasets mgps_mapping mgps_database mgps_stitching PRIVATE nlohmann_json::nlohmann_json)
target_link_libraries(mgps PRIVATE mgps_simulation)
