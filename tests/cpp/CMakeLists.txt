# GoogleTest suite of the C++ library, run by ctest.
include(GoogleTest)
file(GLOB _smc_test_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp")
add_executable(sparsemocap_tests ${_smc_test_sources})
# nanoflann: the second, independent reference of the k-d tree (test_knn_nanoflann.cpp).
target_link_libraries(sparsemocap_tests PRIVATE sparsemocap::core nanoflann::nanoflann GTest::gtest_main)
sparsemocap_set_warnings(sparsemocap_tests)
gtest_discover_tests(sparsemocap_tests DISCOVERY_TIMEOUT 60)
# Tests of private parts of the library (the JSON parser) see cpp/src.
target_include_directories(sparsemocap_tests PRIVATE ${PROJECT_SOURCE_DIR}/cpp/src)

# find_package consumer: install this build tree into a temporary prefix, then
# configure, build and run tests/cpp/consumer against it, and the same for the
# example programs of examples/cpp (run on data written by make_example_data).
if(SPARSEMOCAP_INSTALL AND NOT SKBUILD)
  set(_smc_examples_dir "${PROJECT_SOURCE_DIR}/examples/cpp")
  set(_smc_example_args "")
  if(EXISTS "${_smc_examples_dir}/CMakeLists.txt")
    # Writes a tiny motion database and recordings for reconstruct_stream.
    add_executable(sparsemocap_make_example_data consumer/make_example_data.cpp)
    target_link_libraries(sparsemocap_make_example_data PRIVATE sparsemocap::core)
    sparsemocap_set_warnings(sparsemocap_make_example_data)
    set(_smc_example_args
      -DEXAMPLES_DIR=${_smc_examples_dir}
      -DEXAMPLE_DATA_TOOL=$<TARGET_FILE:sparsemocap_make_example_data>)
  endif()
  set(_smc_consumer_cxx_flags "")
  set(_smc_consumer_link_flags "")
  if(SPARSEMOCAP_SANITIZERS)
    set(_smc_consumer_cxx_flags "-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer")
    set(_smc_consumer_link_flags "-fsanitize=address,undefined")
  endif()
  add_test(NAME consumer_find_package
    COMMAND ${CMAKE_COMMAND}
      -DBUILD_DIR=${PROJECT_BINARY_DIR}
      -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
      -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer
      -DGENERATOR=${CMAKE_GENERATOR}
      -DCONFIG=$<CONFIG>
      -DCXX_COMPILER=${CMAKE_CXX_COMPILER}
      "-DCXX_FLAGS=${_smc_consumer_cxx_flags}"
      "-DLINKER_FLAGS=${_smc_consumer_link_flags}"
      ${_smc_example_args}
      -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer.cmake)
  set_tests_properties(consumer_find_package PROPERTIES TIMEOUT 300 LABELS consumer)
endif()
