// Declarations of the bind_* functions that module.cpp calls, one per
// bind_<class>.cpp file.
#pragma once

#include <pybind11/pybind11.h>

namespace sparsemocap::bindings {

void bind_version(pybind11::module_& m);
void bind_errors(pybind11::module_& m);
void bind_knn(pybind11::module_& m);
void bind_database(pybind11::module_& m);
void bind_graph(pybind11::module_& m);
void bind_pose_solver(pybind11::module_& m);
void bind_reconstructor(pybind11::module_& m);

}  // namespace sparsemocap::bindings
