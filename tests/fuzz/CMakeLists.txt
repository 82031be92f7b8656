# libFuzzer targets of the C++ readers (issue 13): the JSON parser of
# manifest.json, the .npy header reader and Database::open. Configured with
# -DSPARSEMOCAP_FUZZ=ON and clang (see tests/fuzz/README.md); the whole
# build is then instrumented (FuzzFlags.cmake), these executables also link
# libFuzzer's main.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "SPARSEMOCAP_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
endif()
foreach(_smc_fuzz json npy_header database)
  add_executable(fuzz_${_smc_fuzz} fuzz_${_smc_fuzz}.cpp)
  target_link_libraries(fuzz_${_smc_fuzz} PRIVATE sparsemocap::core)
  target_link_options(fuzz_${_smc_fuzz} PRIVATE -fsanitize=fuzzer)
  sparsemocap_set_warnings(fuzz_${_smc_fuzz})
endforeach()
# The JSON parser is private to the library.
target_include_directories(fuzz_json PRIVATE ${PROJECT_SOURCE_DIR}/cpp/src)
