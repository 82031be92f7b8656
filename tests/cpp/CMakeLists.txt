# GoogleTest suite of the C++ library, run by ctest.
include(GoogleTest)
file(GLOB _smc_test_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp")
add_executable(sparsemocap_tests ${_smc_test_sources})
target_link_libraries(sparsemocap_tests PRIVATE sparsemocap::core GTest::gtest_main)
sparsemocap_set_warnings(sparsemocap_tests)
gtest_discover_tests(sparsemocap_tests DISCOVERY_TIMEOUT 60)
# Tests of private parts of the library (the JSON parser) see src/core.
target_include_directories(sparsemocap_tests PRIVATE ${PROJECT_SOURCE_DIR}/src/core)
