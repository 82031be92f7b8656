// The compiled module sparsemocap._core. It only lists the bind_* calls, one
// per bind_<class>.cpp file (declared in bindings.hpp).
#include "bindings.hpp"

PYBIND11_MODULE(_core, m) {
  m.doc() = "Compiled core of sparsemocap (private; use the sparsemocap package)";
  sparsemocap::bindings::bind_version(m);
  sparsemocap::bindings::bind_errors(m);
  sparsemocap::bindings::bind_knn(m);
  sparsemocap::bindings::bind_database(m);
  sparsemocap::bindings::bind_graph(m);
  sparsemocap::bindings::bind_pose_solver(m);
  sparsemocap::bindings::bind_reconstructor(m);
}
