# A downstream project that uses an installed sparsemocap through its CMake
# package, the way a user would. Run by the ctest test
# "consumer_find_package" (see run_consumer.cmake).
cmake_minimum_required(VERSION 3.18...3.31)
project(sparsemocap_consumer LANGUAGES CXX)

find_package(sparsemocap CONFIG REQUIRED)
message(STATUS "consumer: sparsemocap ${sparsemocap_VERSION} from ${sparsemocap_DIR}")

add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE sparsemocap::core)
