# GoogleTest suite of the C++ library, run by ctest.
include(GoogleTest)
file(GLOB _smc_test_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp")
add_executable(sparsemocap_tests ${_smc_test_sources})
target_link_libraries(sparsemocap_tests PRIVATE sparsemocap::core GTest::gtest_main)
sparsemocap_set_warnings(sparsemocap_tests)
gtest_discover_tests(sparsemocap_tests DISCOVERY_TIMEOUT 60)
# Tests of private parts of the library (the JSON parser) see src/core.
target_include_directories(sparsemocap_tests PRIVATE ${PROJECT_SOURCE_DIR}/src/core)

# find_package consumer: install this build tree into a temporary prefix, then
# configure, build and run tests/cpp/consumer against it.
if(SPARSEMOCAP_INSTALL AND NOT SKBUILD)
  set(_smc_consumer_cxx_flags "")
  set(_smc_consumer_link_flags "")
  if(SPARSEMOCAP_SANITIZERS)
    set(_smc_consumer_cxx_flags "-fsanitize=address,undefined")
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
      -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer.cmake)
  set_tests_properties(consumer_find_package PROPERTIES TIMEOUT 300 LABELS consumer)
endif()
