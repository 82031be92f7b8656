// C++ exceptions -> Python exceptions, with the C++ message:
//   sparsemocap::DatabaseError    -> sparsemocap.errors.DatabaseError
//   sparsemocap::SensorError      -> sparsemocap.errors.SensorError
//   sparsemocap::ReconstructionError -> sparsemocap.errors.ReconstructionError
//   sparsemocap::InvalidArgument  -> sparsemocap._core.InvalidArgumentError
//                                    (subclass of SparsemocapError and ValueError)
//   sparsemocap::FormatError,
//   other sparsemocap::Error      -> sparsemocap.errors.SparsemocapError
// sparsemocap.errors is imported while _core initialises. That is no cycle:
// sparsemocap/__init__ imports _core first, but by then the package object
// and its __path__ exist, and errors.py imports nothing of the package.
#include <pybind11/pybind11.h>

#include <exception>

#include "bindings.hpp"
#include "sparsemocap/errors.hpp"

namespace py = pybind11;

namespace sparsemocap::bindings {

namespace {
// Strong references kept for the life of the process (never released: the
// translator may run until interpreter shutdown).
PyObject* g_base = nullptr;
PyObject* g_database = nullptr;
PyObject* g_invalid = nullptr;
PyObject* g_sensor = nullptr;
PyObject* g_reconstruction = nullptr;
}  // namespace

void bind_errors(py::module_& m) {
  py::module_ errors = py::module_::import("sparsemocap.errors");
  py::object base = errors.attr("SparsemocapError");
  py::object database = errors.attr("DatabaseError");
  py::object sensor = errors.attr("SensorError");
  py::object reconstruction = errors.attr("ReconstructionError");
  py::object type = py::reinterpret_borrow<py::object>(reinterpret_cast<PyObject*>(&PyType_Type));
  py::dict ns;
  ns["__module__"] = "sparsemocap._core";
  ns["__doc__"] =
      "An argument is out of its domain (empty data, k out of range, NaN/inf, wrong shape, unknown "
      "name). Raised by the compiled core; a SparsemocapError and a ValueError.";
  py::object invalid = type("InvalidArgumentError",
                            py::make_tuple(base, py::reinterpret_borrow<py::object>(PyExc_ValueError)), ns);
  m.attr("SparsemocapError") = base;
  m.attr("DatabaseError") = database;
  m.attr("InvalidArgumentError") = invalid;

  g_base = base.release().ptr();
  g_database = database.release().ptr();
  g_invalid = invalid.release().ptr();
  g_sensor = sensor.release().ptr();
  g_reconstruction = reconstruction.release().ptr();

  py::register_exception_translator([](std::exception_ptr p) {
    if (!p) return;
    try {
      std::rethrow_exception(p);
    } catch (const DatabaseError& e) {
      PyErr_SetString(g_database, e.what());
    } catch (const SensorError& e) {
      PyErr_SetString(g_sensor, e.what());
    } catch (const ReconstructionError& e) {
      PyErr_SetString(g_reconstruction, e.what());
    } catch (const InvalidArgument& e) {
      PyErr_SetString(g_invalid, e.what());
    } catch (const Error& e) {
      PyErr_SetString(g_base, e.what());
    }
  });
}

}  // namespace sparsemocap::bindings
