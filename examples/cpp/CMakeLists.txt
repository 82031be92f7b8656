# C++ example programs of sparsemocap (README.md beside this file).
#
# Standalone, against an installed sparsemocap:
#   cmake -S examples/cpp -B build/examples -DCMAKE_PREFIX_PATH=<prefix>
#   cmake --build build/examples
# In-tree: the top-level project adds this folder when
# SPARSEMOCAP_BUILD_EXAMPLES is ON; sparsemocap::core is then the alias of
# the library being built and find_package is skipped.
cmake_minimum_required(VERSION 3.18...3.31)
project(sparsemocap_examples LANGUAGES CXX)

if(NOT TARGET sparsemocap::core)
  find_package(sparsemocap CONFIG REQUIRED)
  message(STATUS "sparsemocap examples: sparsemocap ${sparsemocap_VERSION} from ${sparsemocap_DIR}")
  if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
  endif()
endif()

add_executable(reconstruct_stream reconstruct_stream.cpp recording_csv.cpp recording_csv.hpp bvh_writer.cpp
                                  bvh_writer.hpp)
target_link_libraries(reconstruct_stream PRIVATE sparsemocap::core)
target_compile_features(reconstruct_stream PRIVATE cxx_std_17)
set_target_properties(reconstruct_stream PROPERTIES CXX_EXTENSIONS OFF)
if(COMMAND sparsemocap_set_warnings)
  sparsemocap_set_warnings(reconstruct_stream)  # in-tree: the project's warning flags
elseif(MSVC)
  target_compile_options(reconstruct_stream PRIVATE /W4)
else()
  target_compile_options(reconstruct_stream PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
                                                    -Wno-sign-conversion)
endif()
