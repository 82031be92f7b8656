// The single source of the sparsemocap version. scikit-build-core reads the
// string below with a regex (pyproject.toml), CMake reads it for
// project(VERSION), and the C++ library and Python module report it.
#pragma once

#define SPARSEMOCAP_VERSION "0.1.0"

namespace sparsemocap {

/// The library version, e.g. "0.1.0".
const char* version() noexcept;

}  // namespace sparsemocap
