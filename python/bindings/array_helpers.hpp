// Helpers shared by the bind_*.cpp files: numpy shape checks with messages
// that name the argument, and the string <-> enum conversions of the C++
// settings (one spelling each). Header-only, internal to the bindings.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstdint>
#include <initializer_list>
#include <string>

#include "sparsemocap/accel_reconstruction.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/graph.hpp"
#include "sparsemocap/pose_solver.hpp"
#include "sparsemocap/reconstructor.hpp"

namespace sparsemocap::bindings {

namespace py = pybind11;

using FloatArray = py::array_t<float, py::array::c_style | py::array::forcecast>;
using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Int32Array = py::array_t<std::int32_t, py::array::c_style | py::array::forcecast>;
using Int64Array = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;

/// "(3, 4)", "(5,)".
inline std::string shape_of(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t d = 0; d < a.ndim(); ++d) s += (d ? ", " : "") + std::to_string(a.shape(d));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

/// Throws InvalidArgument "<who>: <name> must have shape (n, *, 3), got (...)"
/// unless `a` has that shape (-1 = any extent).
inline void check_shape(const py::array& a, const char* who, const char* name,
                        std::initializer_list<py::ssize_t> shape) {
  bool ok = a.ndim() == static_cast<py::ssize_t>(shape.size());
  py::ssize_t d = 0;
  std::string want = "(";
  for (py::ssize_t n : shape) {
    if (ok && n >= 0 && a.shape(d) != n) ok = false;
    want += (d ? ", " : "") + (n >= 0 ? std::to_string(n) : std::string("*"));
    ++d;
  }
  want += shape.size() == 1 ? ",)" : ")";
  if (!ok) throw InvalidArgument(std::string(who) + ": " + name + " must have shape " + want + ", got " + shape_of(a));
}

/// A C-contiguous array of T converted from `obj` (no copy when it already
/// is one), checked against `shape`.
template <typename ArrayT>
ArrayT as_array(const py::object& obj, const char* who, const char* name, std::initializer_list<py::ssize_t> shape) {
  ArrayT a = ArrayT::ensure(obj);
  if (!a) throw py::error_already_set();
  check_shape(a, who, name, shape);
  return a;
}

/// Throws InvalidArgument unless v >= 0; returns it as a size.
inline std::size_t non_negative(std::int64_t v, const char* who, const char* name) {
  if (v < 0) throw InvalidArgument(std::string(who) + ": " + name + " must be >= 0, got " + std::to_string(v));
  return static_cast<std::size_t>(v);
}

// --- enums: one spelling each ------------------------------------------------

inline ReconstructionTrigger parse_trigger(const std::string& s) {
  if (s == "no_path_reaches_min") return ReconstructionTrigger::kNoPathReachesMin;
  if (s == "always") return ReconstructionTrigger::kAlways;
  throw InvalidArgument("trigger must be 'no_path_reaches_min' or 'always', got '" + s + "'");
}
inline const char* trigger_name(ReconstructionTrigger t) {
  return t == ReconstructionTrigger::kAlways ? "always" : "no_path_reaches_min";
}

inline AccelStencil parse_stencil(const std::string& s) {
  if (s == "central") return AccelStencil::kCentral;
  if (s == "backward") return AccelStencil::kBackward;
  throw InvalidArgument("stencil must be 'central' or 'backward', got '" + s + "'");
}
inline const char* stencil_name(AccelStencil s) { return s == AccelStencil::kBackward ? "backward" : "central"; }

inline ControlSource parse_control(const std::string& s) {
  if (s == "sequence") return ControlSource::kOutputSequence;
  if (s == "given") return ControlSource::kGiven;
  throw InvalidArgument("control must be 'sequence' or 'given', got '" + s + "'");
}
inline const char* control_name(ControlSource c) { return c == ControlSource::kGiven ? "given" : "sequence"; }

inline PoseMode parse_mode(const std::string& s) {
  if (s == "select") return PoseMode::kSelect;
  if (s == "optimise") return PoseMode::kOptimise;
  throw ReconstructionError("mode '" + s + "' is not one of ['select', 'optimise']");
}
inline const char* mode_name(PoseMode m) { return m == PoseMode::kOptimise ? "optimise" : "select"; }

inline Smoothing parse_smoothing(const std::string& s) {
  if (s == "causal") return Smoothing::kCausal;
  if (s == "none") return Smoothing::kNone;
  throw ReconstructionError("live smoothing '" + s + "' is not 'causal' or 'none'");
}
inline const char* smoothing_name(Smoothing s) { return s == Smoothing::kCausal ? "causal" : "none"; }

}  // namespace sparsemocap::bindings
