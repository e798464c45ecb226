# Benchmarks (Google Benchmark): speed is measured here, never asserted in tests.
find_package(benchmark REQUIRED)
add_executable(mgps_solve_bench solve_bench.cc)
target_link_libraries(mgps_solve_bench PRIVATE mgps_stitching benchmark::benchmark)
set_target_properties(mgps_solve_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
add_executable(mgps_locate_bench locate_bench.cc)
target_link_libraries(mgps_locate_bench PRIVATE mgps_database mgps_simulation benchmark::benchmark)
set_target_properties(mgps_locate_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
