# GoogleTest suite of the C++ library, run by ctest.
include(GoogleTest)
add_executable(sparsemocap_tests
  test_version.cpp
)
target_link_libraries(sparsemocap_tests PRIVATE sparsemocap::core GTest::gtest_main)
sparsemocap_set_warnings(sparsemocap_tests)
gtest_discover_tests(sparsemocap_tests DISCOVERY_TIMEOUT 60)
