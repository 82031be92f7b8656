// libFuzzer target: the .npy header reader (cpp/src/npy.cpp, parse_npy_header).
// Only sparsemocap::FormatError may escape; the parsed header must describe
// a data block that lies inside the input.
#include <cstddef>
#include <cstdint>

#include "sparsemocap/errors.hpp"
#include "sparsemocap/npy.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    const sparsemocap::NpyHeader h = sparsemocap::parse_npy_header(data, size, "fuzz.npy");
    if (h.data_offset > size) __builtin_trap();  // the header cannot end past the bytes given
    for (const auto d : h.shape) {
      if (d < 0) __builtin_trap();
    }
  } catch (const sparsemocap::FormatError&) {
    // the documented refusal
  }
  return 0;
}
