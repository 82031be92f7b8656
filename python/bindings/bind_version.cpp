#include "bindings.hpp"

#include "sparsemocap/version.hpp"

namespace sparsemocap::bindings {

void bind_version(pybind11::module_& m) { m.attr("__version__") = sparsemocap::version(); }

}  // namespace sparsemocap::bindings
