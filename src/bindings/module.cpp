// The compiled module sparsemocap._core. It only lists the bind_* calls.
#include "bindings.hpp"

#include "sparsemocap/version.hpp"

namespace py = pybind11;

PYBIND11_MODULE(_core, m) {
  m.doc() = "Compiled core of sparsemocap (private; use the sparsemocap package)";
  sparsemocap::bindings::bind_version(m);
}

namespace sparsemocap::bindings {

void bind_version(py::module_& m) {
  m.attr("__version__") = sparsemocap::version();
}

}  // namespace sparsemocap::bindings
