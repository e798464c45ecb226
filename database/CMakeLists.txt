# PCA basis, database build and file format, the descriptor kd-trees, localization.
file(GLOB mgps_database_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(mgps_database ${mgps_database_sources})
target_link_libraries(mgps_database PUBLIC mgps_datasets ${GeographicLib_LIBRARIES})
target_include_directories(mgps_database SYSTEM PUBLIC ${GeographicLib_INCLUDE_DIRS})
# The universal basis ships in the source tree (database/data/universal.pca).
get_filename_component(mgps_source_dir ${CMAKE_CURRENT_SOURCE_DIR} DIRECTORY)
target_compile_definitions(mgps_database PRIVATE MGPS_SOURCE_DIR="${mgps_source_dir}")
target_link_libraries(mgps PRIVATE mgps_database)
