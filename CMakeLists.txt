cmake_minimum_required(VERSION 3.16)
project(mgps VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
add_compile_options(-Wall -Wextra)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(Dependencies)

option(MGPS_BUILD_TESTS "Build the gtest suites" ON)
if(MGPS_BUILD_TESTS)
  enable_testing()
endif()

# Registers tests/<module>/*_test.cc as one gtest binary per module, named module/test in ctest.
function(mgps_add_module_tests module)
  if(NOT MGPS_BUILD_TESTS)
    return()
  endif()
  file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/${module}/*_test.cc)
  if(NOT test_sources)
    return()
  endif()
  add_executable(${module}_tests ${test_sources})
  target_link_libraries(${module}_tests PRIVATE ${ARGN} mgps_test_main)
  target_compile_definitions(${module}_tests PRIVATE MGPS_BINARY_DIR="${CMAKE_BINARY_DIR}")
  include(GoogleTest)
  gtest_discover_tests(${module}_tests TEST_PREFIX "${module}/" DISCOVERY_TIMEOUT 60
                       PROPERTIES ENVIRONMENT "MGPS_BIN=$<TARGET_FILE:mgps>")
endfunction()

# The program first, so that each module's CMakeLists can link its stage commands into it.
add_executable(mgps tools/mgps.cc)

add_subdirectory(core)
add_subdirectory(datasets)
target_link_libraries(mgps PRIVATE mgps_datasets)
# The synthetic ground and camera; used by the program, the tests and the benchmarks only.
add_subdirectory(simulation)
# Modules in layer order (docs/design.md section 2); each appears with its CMakeLists.txt.
set(MGPS_OPTIONAL_MODULES mapping stitching database eval)
foreach(module ${MGPS_OPTIONAL_MODULES})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()

if(TARGET mgps_stitching)
  add_subdirectory(bench)
endif()

if(MGPS_BUILD_TESTS)
  add_library(mgps_test_main STATIC tests/test_main.cc)
  target_link_libraries(mgps_test_main PUBLIC mgps_core GTest::gtest GTest::gmock)
  mgps_add_module_tests(core mgps_core)
  # The tests of the other modules make their scenes with the simulation module's generator.
  mgps_add_module_tests(datasets mgps_datasets mgps_simulation)
  mgps_add_module_tests(simulation mgps_simulation)
  foreach(module ${MGPS_OPTIONAL_MODULES})
    if(TARGET mgps_${module})
      mgps_add_module_tests(${module} mgps_${module} mgps_simulation)
    endif()
  endforeach()
endif()
