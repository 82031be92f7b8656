// sparsemocap._core.Database: the C++ reader of a database directory
// (cpp/include/sparsemocap/database.hpp). Arrays are read-only numpy views of the
// memory-mapped files, without copies; each view holds a reference to the
// Database object, so the mapping lives as long as any view.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "bindings.hpp"
#include "sparsemocap/database.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/npy.hpp"

namespace py = pybind11;
using namespace pybind11::literals;

namespace sparsemocap::bindings {

namespace {

// A read-only numpy view of one database array whose base is `owner`.
py::array array_view(const Database& db, py::handle owner, const std::string& name) {
  const ArrayView v = db.array(name);
  const py::dtype dt = v.dtype == DType::kFloat32 ? py::dtype::of<float>() : py::dtype::of<std::int32_t>();
  std::vector<py::ssize_t> shape(v.shape.begin(), v.shape.end());
  py::array a(dt, shape, v.data, owner);
  a.attr("setflags")("write"_a = false);
  return a;
}

void add_array_property(py::class_<Database>& cls, const char* name, const char* doc) {
  const std::string key = name;
  cls.def_property_readonly(
      name,
      [key](py::object self) { return array_view(self.cast<const Database&>(), self, key); }, doc);
}

}  // namespace

void bind_database(py::module_& m) {
  m.def(
      "sha256_hex",
      [](const py::buffer& data, bool portable) {
        const py::buffer_info info = data.request();
        if (!PyBuffer_IsContiguous(info.view(), 'C'))
          throw InvalidArgument("sha256_hex: the buffer must be C-contiguous");
        const auto n = static_cast<std::size_t>(info.size * info.itemsize);
        py::gil_scoped_release release;
        Sha256 h(!portable);
        h.update(info.ptr, n);
        return Sha256::hex(h.finish());
      },
      "data"_a, "portable"_a = false,
      "Lower-case hex SHA-256 of a contiguous buffer: the C++ SHA-256 that checks database files "
      "(the CPU's SHA extensions when present; portable=True: always the portable code).");
  m.attr("SHA256_HARDWARE") = detail::sha256_hardware_available();
  py::class_<ClipInfo>(m, "ClipInfo", "One clip of a database: rows start … start + length - 1.")
      .def_readonly("name", &ClipInfo::name)
      .def_readonly("performer", &ClipInfo::performer)
      .def_readonly("motion_class", &ClipInfo::motion_class)
      .def_readonly("source", &ClipInfo::source)
      .def_readonly("source_fps", &ClipInfo::source_fps)
      .def_readonly("start", &ClipInfo::start)
      .def_readonly("length", &ClipInfo::length)
      .def("__repr__", [](const ClipInfo& c) {
        return "ClipInfo(name='" + c.name + "', performer='" + c.performer + "', motion_class='" + c.motion_class +
               "', start=" + std::to_string(c.start) + ", length=" + std::to_string(c.length) + ")";
      });

  py::class_<SiteInfo>(m, "SiteInfo", "A sensor site: a skeleton node, an offset and a mounting rotation (x y z w).")
      .def_readonly("name", &SiteInfo::name)
      .def_readonly("joint", &SiteInfo::joint)
      .def_property_readonly("offset", [](const SiteInfo& s) { return py::make_tuple(s.offset[0], s.offset[1], s.offset[2]); })
      .def_property_readonly("mount", [](const SiteInfo& s) {
        return py::make_tuple(s.mount[0], s.mount[1], s.mount[2], s.mount[3]);
      })
      .def("__repr__", [](const SiteInfo& s) { return "SiteInfo(name='" + s.name + "', joint='" + s.joint + "')"; });

  py::class_<Database> cls(m, "Database", R"doc(
A motion database directory opened by the C++ reader (docs/database-format.md).

Database(path, verify=False)

Checks the manifest and every array's header and size (and, with verify,
the SHA-256 of every file); raises sparsemocap.errors.DatabaseError naming
the file and the reason. Arrays are read-only zero-copy numpy views of the
memory-mapped files; they keep the database open while they live.
)doc");
  cls.def(py::init([](const std::filesystem::path& path, bool verify) {
            py::gil_scoped_release release;
            return Database::open(path.string(), verify);
          }),
          "path"_a, "verify"_a = false)
      .def_property_readonly("path", &Database::path)
      .def_property_readonly("manifest_json", &Database::manifest_json, "manifest.json as read (text)")
      .def_property_readonly("schema_version", &Database::schema_version)
      .def_property_readonly("package_version", &Database::package_version)
      .def_property_readonly("created", &Database::created)
      .def_property_readonly("n_frames", &Database::n_frames)
      .def("__len__", &Database::n_frames)
      .def_property_readonly("fps", &Database::fps)
      .def_property_readonly("sensor_step",
                             [](const Database& db) -> py::object {
                               if (db.sensor_step() == 0) return py::none();
                               return py::int_(db.sensor_step());
                             })
      .def_property_readonly("gravity", [](const Database& db) {
        const auto g = db.gravity();
        return py::make_tuple(g[0], g[1], g[2]);
      })
      .def_property_readonly("skeleton_name", &Database::skeleton_name)
      .def_property_readonly("n_nodes", &Database::n_nodes)
      .def_property_readonly("node_names", &Database::node_names)
      .def_property_readonly("node_parents", &Database::node_parents)
      .def_property_readonly("node_offsets",
                             [](const Database& db) {
                               const auto& o = db.node_offsets();
                               py::array_t<double> a({static_cast<py::ssize_t>(o.size()), py::ssize_t{3}});
                               auto r = a.mutable_unchecked<2>();
                               for (std::size_t j = 0; j < o.size(); ++j)
                                 for (py::ssize_t c = 0; c < 3; ++c) r(static_cast<py::ssize_t>(j), c) = o[j][static_cast<std::size_t>(c)];
                               return a;
                             })
      .def_property_readonly("rotation_orders", &Database::rotation_orders)
      .def_property_readonly("node_is_end", &Database::node_is_end)
      .def_property_readonly(
          "bone_axes",
          [](const Database& db) -> py::object {
            if (!db.has_bone_axes()) return py::none();
            const auto& q = db.bone_axes();
            py::array_t<double> a({static_cast<py::ssize_t>(q.size()), py::ssize_t{4}});
            auto r = a.mutable_unchecked<2>();
            for (std::size_t j = 0; j < q.size(); ++j)
              for (py::ssize_t c = 0; c < 4; ++c) r(static_cast<py::ssize_t>(j), c) = q[j][static_cast<std::size_t>(c)];
            return std::move(a);
          },
          "skeleton.bone_axes as float64 [J, 4] (x y z w), or None.")
      .def_property_readonly(
          "node_dofs",
          [](const Database& db) -> py::object {
            if (!db.has_dofs()) return py::none();
            return py::cast(db.node_dofs());
          },
          "skeleton.dofs: the channel names of each node, or None.")
      .def_property_readonly("n_sites", &Database::n_sites)
      .def_property_readonly("site_names", &Database::site_names)
      .def_property_readonly("sites", &Database::sites)
      .def("site_index", &Database::site_index, "name"_a)
      .def_property_readonly("clips", &Database::clips)
      .def("clip_of", &Database::clip_of, "frame"_a)
      .def(
          "features",
          [](const Database& db, const std::vector<std::string>& sites) {
            auto rows = std::make_unique<std::vector<float>>();
            {
              py::gil_scoped_release release;
              *rows = db.features(sites);
            }
            const auto n = static_cast<py::ssize_t>(db.n_frames());
            const auto d = static_cast<py::ssize_t>(3 * sites.size());
            float* ptr = rows->data();
            py::capsule owner(rows.get(), [](void* p) { delete static_cast<std::vector<float>*>(p); });
            rows.release();
            return py::array_t<float>({n, d}, ptr, owner);
          },
          "sites"_a,
          "Search features [N, 3*len(sites)] float32 from accelerations, sensors in the given order (a new array).")
      .def("array", [](py::object self, const std::string& name) { return array_view(self.cast<const Database&>(), self, name); },
           "name"_a, "Any array of the database by name, as a read-only view.")
      .def_property_readonly_static("array_names", [](py::object) { return Database::array_names(); })
      .def("__repr__", [](const Database& db) {
        return "<sparsemocap._core.Database " + db.path() + ": " + std::to_string(db.n_frames()) + " frames at " +
               std::to_string(db.fps()) + " fps, " + std::to_string(db.clips().size()) + " clips>";
      });

  add_array_property(cls, "accelerations", "[N, S, 3] float32 specific force, sensor frame, m/s^2");
  add_array_property(cls, "free_accelerations", "[N, S, 3] float32 gravity-free acceleration, heading frame");
  add_array_property(cls, "site_positions", "[N, S, 3] float32 site minus root, heading frame, m");
  add_array_property(cls, "site_orientations", "[N, S, 4] float32 sensor -> heading frame, x y z w");
  add_array_property(cls, "root_velocity", "[N, 3] float32 root velocity, heading frame, m/s");
  add_array_property(cls, "root_height", "[N] float32 root height, m");
  add_array_property(cls, "root_yaw_rate", "[N] float32 heading rate about +Y, rad/s");
  add_array_property(cls, "rotations", "[N, J, 4] float32 local node rotations, x y z w");
  add_array_property(cls, "joint_positions", "[N, J, 3] float32 node minus root, heading frame, m");
  add_array_property(cls, "clip_index", "[N] int32 clip of each row");
  add_array_property(cls, "frame_index", "[N] int32 frame inside the clip");
}

}  // namespace sparsemocap::bindings
