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

# Tests that take seconds each (they build a synthetic map, run a pipeline or the mgps program
# many times) are labelled `slow`, all others `fast`: `make test-fast` runs the fast ones (ctest
# -L fast, docs/usage.md#testing), `make test` all. gtest filters per module, by suite or test.
set(MGPS_SLOW_TESTS_core "Sift.*")
set(MGPS_SLOW_TESTS_datasets "Synth.*:SynthHardDay.*:WornTexture.*:GroundTexture.*:RenderTexturePatch.*")
set(MGPS_SLOW_TESTS_database
    "Tracking.*:EndToEnd.*:HardQuery.*:Batch.*:Mutations.*:CommandLine.*:ShardedLocate.*")
set(MGPS_SLOW_TESTS_stitching "BadInput.*:Photometry.*:CommandLine.*:EndToEnd.*")
set(MGPS_SLOW_TESTS_eval "ProtocolTest.*")
set(MGPS_SLOW_TESTS_tools "*")

# Registers tests/<module>/*_test.cc as one gtest binary per module, named module/test in ctest,
# labelled fast or slow (MGPS_SLOW_TESTS_<module>). A binary whose tests run the mgps program
# depends on it, so that `ctest` never runs an older mgps than the tests.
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
  foreach(source ${test_sources})
    file(READ ${source} text)
    if(text MATCHES "RunMgps|MgpsBinary")
      add_dependencies(${module}_tests mgps)
      break()
    endif()
  endforeach()
  include(GoogleTest)
  set(env "MGPS_BIN=$<TARGET_FILE:mgps>")
  set(slow "${MGPS_SLOW_TESTS_${module}}")
  if(slow STREQUAL "*")
    gtest_discover_tests(${module}_tests TEST_PREFIX "${module}/" DISCOVERY_TIMEOUT 60
                         PROPERTIES ENVIRONMENT "${env}" LABELS slow)
  elseif(slow)
    gtest_discover_tests(${module}_tests TEST_PREFIX "${module}/" DISCOVERY_TIMEOUT 60 TEST_FILTER "${slow}"
                         PROPERTIES ENVIRONMENT "${env}" LABELS slow)
    gtest_discover_tests(${module}_tests TEST_PREFIX "${module}/" DISCOVERY_TIMEOUT 60 TEST_FILTER "-${slow}"
                         PROPERTIES ENVIRONMENT "${env}" LABELS fast)
  else()
    gtest_discover_tests(${module}_tests TEST_PREFIX "${module}/" DISCOVERY_TIMEOUT 60
                         PROPERTIES ENVIRONMENT "${env}" LABELS fast)
  endif()
endfunction()

# The program: the dispatcher and one commands file per module (tools/), which only parse flags,
# call a stage of the module's library and print its summary. The datasets module's commands
# (synth, import/export, textures) are still in datasets/datasets_commands.cc.
add_executable(mgps tools/mgps.cc tools/command.cc tools/mapping_commands.cc tools/stitching_commands.cc
                    tools/database_commands.cc tools/eval_commands.cc)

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
  # The tests make their scenes with the simulation module's generator, and the datasets and
  # database tests their WORK/features with the features stage (mapping).
  mgps_add_module_tests(datasets mgps_datasets mgps_mapping mgps_simulation)
  mgps_add_module_tests(simulation mgps_simulation)
  mgps_add_module_tests(mapping mgps_mapping mgps_simulation)
  mgps_add_module_tests(stitching mgps_stitching mgps_simulation)
  mgps_add_module_tests(database mgps_database mgps_mapping mgps_simulation)
  mgps_add_module_tests(eval mgps_eval mgps_simulation)
  # The command-line tests of the mgps program, every stage.
  mgps_add_module_tests(tools mgps_eval mgps_simulation)
  # The scripts: mapping through Slurm on a one-node cluster equals the local run (scripts/slurm/).
  add_test(NAME scripts/slurm_map
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tests/scripts/slurm_map_test.sh $<TARGET_FILE:mgps>
                   ${CMAKE_CURRENT_SOURCE_DIR})
  set_tests_properties(scripts/slurm_map PROPERTIES LABELS slow TIMEOUT 900)
endif()
