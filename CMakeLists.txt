cmake_minimum_required(VERSION 3.18...3.31)

# The version comes from the one header that also feeds the Python metadata.
file(READ "${CMAKE_CURRENT_SOURCE_DIR}/cpp/include/sparsemocap/version.hpp" _smc_version_header)
string(REGEX MATCH "#define SPARSEMOCAP_VERSION \"([0-9]+\\.[0-9]+\\.[0-9]+)[^\"]*\"" _ "${_smc_version_header}")
set(SPARSEMOCAP_VERSION "${CMAKE_MATCH_1}")

project(sparsemocap VERSION ${SPARSEMOCAP_VERSION} LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

if(DEFINED SKBUILD)
  set(_smc_default_python ON)
  set(_smc_default_tests OFF)
else()
  set(_smc_default_python OFF)
  set(_smc_default_tests ON)
endif()
option(SPARSEMOCAP_BUILD_PYTHON "Build the pybind11 module _core" ${_smc_default_python})
option(SPARSEMOCAP_BUILD_TESTS "Build the GoogleTest suite (ctest)" ${_smc_default_tests})
option(SPARSEMOCAP_BUILD_EXAMPLES "Build the C++ example programs" ${_smc_default_tests})
option(SPARSEMOCAP_ALLOW_DOWNLOADS "Fetch missing dependencies with FetchContent" ON)
option(SPARSEMOCAP_SANITIZERS "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(SPARSEMOCAP_INSTALL "Install the C++ library, headers and CMake package" ON)
option(SPARSEMOCAP_FUZZ "Build the libFuzzer targets of tests/fuzz (clang; instruments the build)" OFF)

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(CompilerWarnings)
include(Sanitizers)
include(Dependencies)
if(SPARSEMOCAP_FUZZ)
  include(${CMAKE_CURRENT_SOURCE_DIR}/tests/fuzz/FuzzFlags.cmake)
endif()

add_subdirectory(cpp/src)

if(SPARSEMOCAP_BUILD_PYTHON)
  add_subdirectory(python/bindings)
endif()

if(SPARSEMOCAP_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests/cpp)
endif()

if(SPARSEMOCAP_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

if(SPARSEMOCAP_BUILD_EXAMPLES AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/examples/cpp/CMakeLists.txt")
  add_subdirectory(examples/cpp)
endif()

if(SPARSEMOCAP_INSTALL AND NOT SKBUILD)
  include(Install)
endif()
