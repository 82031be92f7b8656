# The C++ library. Public headers live in cpp/include/sparsemocap and never
# include nanoflann or pybind11.
# Every .cpp in this folder belongs to the library (CONFIGURE_DEPENDS re-globs
# on build, so adding a file needs no edit here).
file(GLOB _smc_core_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.cpp")
add_library(sparsemocap_core STATIC ${_smc_core_sources})
add_library(sparsemocap::core ALIAS sparsemocap_core)
set_target_properties(sparsemocap_core PROPERTIES
  POSITION_INDEPENDENT_CODE ON
  EXPORT_NAME core
  OUTPUT_NAME sparsemocap_core)
target_include_directories(sparsemocap_core PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/cpp/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(sparsemocap_core PRIVATE $<BUILD_INTERFACE:nanoflann::nanoflann>)
target_compile_features(sparsemocap_core PUBLIC cxx_std_17)
find_package(Threads REQUIRED)
target_link_libraries(sparsemocap_core PUBLIC Threads::Threads)
sparsemocap_set_warnings(sparsemocap_core)
# knn.cpp: a row's distance must be the same float in every code path (SIMD
# leaf scan, seeds, brute force), so no fused multiply-add (knn.hpp).
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  set_source_files_properties(knn.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
endif()
