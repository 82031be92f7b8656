// sparsemocap._core.GraphConfig, PoseSolverConfig, ReconstructorConfig and
// Reconstructor (cpp/include/sparsemocap/reconstructor.hpp): the whole
// online pipeline, one call per frame (push) or per recording (run), with
// the GIL released while C++ works. The configs are bound as classes whose
// attributes are the C++ fields (their defaults are the C++ ones: there is
// no second set here).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "array_helpers.hpp"
#include "bindings.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/feature_filter.hpp"
#include "sparsemocap/reconstructor.hpp"

namespace py = pybind11;
using namespace pybind11::literals;

namespace sparsemocap::bindings {

namespace {

/// A numpy array that owns `values` (moved to the heap, freed with the array).
template <typename T>
py::array_t<T> owning_array(std::vector<T>&& values, std::vector<py::ssize_t> shape) {
  auto* heap = new std::vector<T>(std::move(values));
  py::capsule owner(heap, [](void* p) { delete static_cast<std::vector<T>*>(p); });
  return py::array_t<T>(shape, heap->data(), owner);
}

/// A size_t field settable from Python with a clear error for a negative value.
template <typename C>
void size_field(py::class_<C>& cls, const char* name, std::size_t C::*field, const char* doc) {
  const std::string who = std::string(cls.attr("__name__").template cast<std::string>()) + "." + name;
  cls.def_property(
      name, [field](const C& c) { return c.*field; },
      [field, who](C& c, std::int64_t v) {
        if (v < 0) throw ReconstructionError(who + " must be >= 0, got " + std::to_string(v));
        c.*field = static_cast<std::size_t>(v);
      },
      doc);
}

/// Sets the attributes named by `kwargs` on a default-constructed config.
template <typename C>
C from_kwargs(const py::kwargs& kwargs) {
  py::object obj = py::cast(C{});
  for (const auto& item : kwargs) {
    const std::string key = item.first.cast<std::string>();
    if (!py::hasattr(obj, key.c_str()))
      throw ReconstructionError(std::string(py::str(py::type::of(obj).attr("__name__"))) + " has no field '" + key + "'");
    obj.attr(key.c_str()) = item.second;
  }
  return obj.cast<C>();
}

std::string fmt(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

std::string graph_repr(const GraphConfig& c) {
  return "GraphConfig(window=" + std::to_string(c.window) + ", min_path=" + std::to_string(c.min_path) +
         ", max_step=" + std::to_string(c.max_step) + ", n_paths=" + std::to_string(c.n_paths) +
         ", accel_edges=" + (c.accel_edges ? "True" : "False") + ", threshold=" + fmt(c.threshold) +
         ", trigger='" + trigger_name(c.trigger) + "', stencil='" + stencil_name(c.stencil) +
         "', reconstruction_cost_weight=" + fmt(c.reconstruction_cost_weight) + ")";
}

std::string solver_repr(const PoseSolverConfig& c) {
  return "PoseSolverConfig(w_control=" + fmt(c.w_control) + ", w_prior=" + fmt(c.w_prior) +
         ", w_smooth=" + fmt(c.w_smooth) + ", iterations=" + std::to_string(c.iterations) +
         ", damping=" + fmt(c.damping) + ", pca_components=" + std::to_string(c.pca_components) +
         ", prior_epsilon=" + fmt(c.prior_epsilon) + ", smooth_order=" + std::to_string(c.smooth_order) +
         ", stencil='" + stencil_name(c.stencil) + "', control='" + control_name(c.control_source) +
         "', tolerance=" + fmt(c.tolerance) + ")";
}

std::string config_repr(const ReconstructorConfig& c) {
  std::string sensors = "[";
  for (std::size_t i = 0; i < c.sensors.size(); ++i) sensors += (i ? ", '" : "'") + c.sensors[i] + "'";
  sensors += "]";
  std::string weights = "[";
  for (std::size_t i = 0; i < c.weights.size(); ++i) weights += (i ? ", " : "") + fmt(c.weights[i]);
  weights += "]";
  std::string lowpass = "[";
  for (std::size_t i = 0; i < c.feature_lowpass.size(); ++i) lowpass += (i ? ", " : "") + fmt(c.feature_lowpass[i]);
  lowpass += "]";
  std::string heading = "[";
  for (std::size_t i = 0; i < c.orientation_heading.size(); ++i)
    heading += (i ? ", '" : "'") + c.orientation_heading[i] + "'";
  heading += "]";
  return "ReconstructorConfig(sensors=" + sensors + ", weights=" + weights + ", k=" + std::to_string(c.k) +
         ", blend=" + std::to_string(c.blend) + ", mode='" + mode_name(c.mode) + "', smoothing='" +
         smoothing_name(c.smoothing) + "', smoothing_alpha=" + fmt(c.smoothing_alpha) +
         ", smoothing_stages=" + std::to_string(c.smoothing_stages) + ", feature_lowpass=" + lowpass +
         ", lowpass_weight=" + fmt(c.lowpass_weight) + ", orientation_weight=" + fmt(c.orientation_weight) +
         ", orientation_heading=" + heading + ", orientation_window=" + std::to_string(c.orientation_window) +
         ", angular_velocity_weight=" + fmt(c.angular_velocity_weight) +
         ", angular_velocity_lowpass=" + fmt(c.angular_velocity_lowpass) +
         ", blend_weighting='" +
         (c.blend_weighting == BlendWeighting::kKernel ? "kernel" : "inverse") + "', blend_sigma=" +
         fmt(c.blend_sigma) + ", local_regression=" + fmt(c.local_regression) +
         ", orientation_local_regression=" + fmt(c.orientation_local_regression) +
         ", local_regression_sigma=" + fmt(c.local_regression_sigma) +
         ", local_regression_paths=" + std::to_string(c.local_regression_paths) +
         ", local_regression_orientation_block=" + (c.local_regression_orientation_block ? "True" : "False") +
         ", local_regression_max_distance=" + fmt(c.local_regression_max_distance) +
         ", local_regression_readings_block=" + (c.local_regression_readings_block ? "True" : "False") +
         ", local_regression_lags=" + std::to_string(c.local_regression_lags) +
         ", local_regression_smoothing=" + fmt(c.local_regression_smoothing) +
         ", smoothing_spread=" + fmt(c.smoothing_spread) +
         ", search_budget=" + fmt(c.search_budget) + ", search_history=" + std::to_string(c.search_history) +
         ", max_gap=" + std::to_string(c.max_gap) + ", graph=" + graph_repr(c.graph) +
         ", solver=" + solver_repr(c.solver) + ")";
}

py::dict stats_dict(const ReconstructorStats& s) {
  const double frames = static_cast<double>(s.frames == 0 ? 1 : s.frames);
  py::dict d;
  d["frames"] = s.graph.frames;
  d["reconstructed_frames"] = s.graph.reconstructed_frames;
  d["reconstructed_paths"] = s.graph.reconstructed_paths;
  d["reconstructed_edges"] = s.graph.reconstructed_edges;
  d["frames_with_reconstructed_edges"] = s.graph.frames_with_reconstructed_edges;
  d["reconstructed_path_edges"] = s.graph.reconstructed_path_edges;
  d["frames_reaching_min_path"] = s.graph.frames_reaching_min_path;
  d["ratio"] = static_cast<double>(s.graph.reconstructed_frames) / frames;
  d["search_seconds_per_frame"] = s.search_seconds / frames;
  d["graph_seconds_per_frame"] = s.graph_seconds / frames;
  d["pose_seconds_per_frame"] = s.pose_seconds / frames;
  d["seconds_per_frame"] = (s.search_seconds + s.graph_seconds + s.pose_seconds) / frames;
  d["search_work"] = s.search_work;
  d["searches_cut"] = s.searches_cut;
  return d;
}

/// The Reconstructor and the Python Database object it came from (kept alive
/// so that numpy views of the database stay valid beside it).
struct PyReconstructor {
  py::object database;           // the _core.Database, or None
  std::vector<py::object> keep;  // the arrays of from_arrays()
  std::unique_ptr<Reconstructor> rec;
};

/// A Reconstructor over in-memory arrays (e.g. a subset of a database's
/// clips); the arrays are used in place when float32 / int32 C-contiguous.
std::unique_ptr<PyReconstructor> from_arrays(const std::string& path, double fps,
                                             const std::vector<std::string>& node_names,
                                             const std::vector<std::int64_t>& node_parents, const py::object& node_offsets,
                                             const py::list& sites, const py::dict& arrays,
                                             const ReconstructorConfig& config, const std::array<double, 3>& gravity) {
  const char* who = "Reconstructor.from_arrays";
  auto out = std::make_unique<PyReconstructor>();
  out->database = py::none();
  MotionView v;
  v.path = path;
  v.fps = fps;
  v.node_names = node_names;
  v.node_parents = node_parents;
  v.gravity = gravity;
  const auto J = static_cast<py::ssize_t>(node_names.size());
  const DoubleArray offsets = as_array<DoubleArray>(node_offsets, who, "node_offsets", {J, 3});
  v.node_offsets.assign(offsets.data(), offsets.data() + 3 * J);
  for (const py::handle item : sites) {
    const auto t = item.cast<py::tuple>();
    if (t.size() != 4) throw InvalidArgument(std::string(who) + ": a site is (name, joint, offset[3], mount[4])");
    SiteInfo si;
    si.name = t[0].cast<std::string>();
    si.joint = t[1].cast<std::string>();
    const auto off = t[2].cast<std::vector<double>>();
    const auto mount = t[3].cast<std::vector<double>>();
    if (off.size() != 3 || mount.size() != 4)
      throw InvalidArgument(std::string(who) + ": site '" + si.name + "' needs offset[3] and mount[4]");
    for (int c = 0; c < 3; ++c) si.offset[static_cast<std::size_t>(c)] = off[static_cast<std::size_t>(c)];
    for (int c = 0; c < 4; ++c) si.mount[static_cast<std::size_t>(c)] = mount[static_cast<std::size_t>(c)];
    v.sites.push_back(si);
  }
  const auto S = static_cast<py::ssize_t>(v.sites.size());
  auto get = [&](const char* name) -> py::object {
    if (!arrays.contains(name)) throw InvalidArgument(std::string(who) + ": array '" + name + "' missing");
    return arrays[name];
  };
  const Int32Array clips = as_array<Int32Array>(get("clip_index"), who, "clip_index", {-1});
  const py::ssize_t N = clips.shape(0);
  v.n_frames = static_cast<std::size_t>(N);
  v.clip_index = clips.data();
  out->keep.push_back(clips);
  auto f32 = [&](const char* name, std::initializer_list<py::ssize_t> shape) {
    FloatArray a = as_array<FloatArray>(get(name), who, name, shape);
    out->keep.push_back(a);
    return a.data();
  };
  v.accelerations = f32("accelerations", {N, S, 3});
  v.free_accelerations = f32("free_accelerations", {N, S, 3});
  v.site_positions = f32("site_positions", {N, S, 3});
  v.site_orientations = f32("site_orientations", {N, S, 4});
  v.root_velocity = f32("root_velocity", {N, 3});
  v.root_height = f32("root_height", {N});
  v.root_yaw_rate = f32("root_yaw_rate", {N});
  v.rotations = f32("rotations", {N, J, 4});
  v.joint_positions = f32("joint_positions", {N, J, 3});
  out->rec = std::make_unique<Reconstructor>(std::move(v), config);
  return out;
}

py::tuple frame_tuple(FramePose&& p) {
  const auto J = static_cast<py::ssize_t>(p.n_nodes);
  const auto P = static_cast<py::ssize_t>(p.database_frames.size());
  std::vector<double> root(p.root_translation.begin(), p.root_translation.end());
  py::list dropped;
  for (const SensorDrop& d : p.dropped) dropped.append(py::make_tuple(d.sensor, d.missing));
  return py::make_tuple(owning_array(std::move(p.rotations), {J, 4}), owning_array(std::move(root), {3}),
                        owning_array(std::move(p.joint_positions), {J, 3}),
                        owning_array(std::move(p.database_frames), {P}), p.cost, p.path_length, p.reconstructed,
                        py::tuple(py::cast(p.sensors)), dropped, p.held);
}

/// One frame's [S, n] (or [S n]) values of a push argument, checked.
DoubleArray frame_values(const py::object& frame, std::size_t S, std::size_t n, const char* what) {
  DoubleArray values = DoubleArray::ensure(frame);
  if (!values) throw py::error_already_set();
  if (static_cast<std::size_t>(values.size()) != n * S ||
      !(values.ndim() == 1 || (values.ndim() == 2 && values.shape(1) == static_cast<py::ssize_t>(n))))
    throw InvalidArgument(std::string("Reconstructor.push: ") + what + " must have shape (" + std::to_string(S) +
                          ", " + std::to_string(n) + ") or (" + std::to_string(n * S) + ",) (one per sensor), got " +
                          shape_of(values));
  return values;
}

py::tuple push(PyReconstructor& r, const py::object& frame, const py::object& orientation,
               const py::object& angular_velocity) {
  const std::size_t S = r.rec->config().sensors.size();
  const DoubleArray values = frame_values(frame, S, 3, "frame");
  DoubleArray quats, rates;
  if (!orientation.is_none()) quats = frame_values(orientation, S, 4, "orientation");
  if (!angular_velocity.is_none()) rates = frame_values(angular_velocity, S, 3, "angular_velocity");
  const double* data = values.data();
  const double* q = orientation.is_none() ? nullptr : quats.data();
  const double* w = angular_velocity.is_none() ? nullptr : rates.data();
  FramePose pose;
  {
    py::gil_scoped_release release;
    r.rec->push(data, q, w, pose);
  }
  return frame_tuple(std::move(pose));
}

py::dict run(PyReconstructor& r, const py::object& readings, const std::optional<std::string>& smoothing,
             const py::object& on_frame, const py::object& orientations, const py::object& angular_velocities) {
  const auto S = static_cast<py::ssize_t>(r.rec->config().sensors.size());
  const DoubleArray values = as_array<DoubleArray>(readings, "Reconstructor.run", "readings", {-1, S, 3});
  DoubleArray quats;
  if (!orientations.is_none())
    quats = as_array<DoubleArray>(orientations, "Reconstructor.run", "orientations", {values.shape(0), S, 4});
  const double* q = orientations.is_none() ? nullptr : quats.data();
  DoubleArray rates;
  if (!angular_velocities.is_none())
    rates = as_array<DoubleArray>(angular_velocities, "Reconstructor.run", "angular_velocities", {values.shape(0), S, 3});
  const double* w = angular_velocities.is_none() ? nullptr : rates.data();
  std::optional<Smoothing> mode;
  if (smoothing) mode = parse_smoothing(*smoothing);
  const double* data = values.data();
  const auto T = static_cast<std::size_t>(values.shape(0));
  Reconstructor::FrameCallback callback;
  if (!on_frame.is_none()) {
    callback = [&on_frame](std::size_t t, const FramePose& pose) {
      py::gil_scoped_acquire acquire;
      on_frame(t, frame_tuple(FramePose(pose)));
    };
  }
  RunResult out;
  {
    py::gil_scoped_release release;
    out = r.rec->run(data, q, w, T, mode, callback);
  }
  const auto t = static_cast<py::ssize_t>(out.n_frames), J = static_cast<py::ssize_t>(out.n_nodes);
  py::list drops;
  for (const RunResult::Drop& d : out.drops) drops.append(py::make_tuple(d.frame, d.sensor, d.missing));
  py::dict d;
  d["rotations"] = owning_array(std::move(out.rotations), {t, J, 4});
  d["root_translation"] = owning_array(std::move(out.root_translation), {t, 3});
  d["joint_positions"] = owning_array(std::move(out.joint_positions), {t, J, 3});
  d["database_frames"] = owning_array(std::move(out.database_frames), {t});
  d["costs"] = owning_array(std::move(out.costs), {t});
  py::array_t<bool> rec_flags(t);
  for (py::ssize_t i = 0; i < t; ++i) rec_flags.mutable_data()[i] = out.reconstructed[static_cast<std::size_t>(i)] != 0;
  d["reconstructed"] = rec_flags;
  d["drops"] = drops;
  return d;
}

/// orientation_features() of every frame: [T, n, 4] -> [T, 9 n] float32.
py::array_t<float> orientation_rows(const py::object& quats, const std::vector<std::size_t>& heading) {
  const DoubleArray q = as_array<DoubleArray>(quats, "orientation_features", "quats", {-1, -1, 4});
  const auto T = static_cast<std::size_t>(q.shape(0)), n = static_cast<std::size_t>(q.shape(1));
  if (heading.empty()) throw InvalidArgument("orientation_features: heading must name at least one sensor");
  for (std::size_t h : heading)
    if (h >= n) throw InvalidArgument("orientation_features: heading index " + std::to_string(h) + " >= " + std::to_string(n));
  std::vector<float> out(T * kOrientationFeatures * n);
  for (std::size_t t = 0; t < T; ++t)
    orientation_features(q.data() + t * n * 4, n, heading, out.data() + t * kOrientationFeatures * n);
  return owning_array(std::move(out), {static_cast<py::ssize_t>(T), static_cast<py::ssize_t>(kOrientationFeatures * n)});
}

/// angular_velocity_rows() of in-memory arrays: -> [N, 3 |sites|] float32.
py::array_t<float> angular_velocity_features(const py::object& site_orientations, const py::object& root_yaw_rate,
                                             const py::object& clip_index, const std::vector<std::size_t>& sites,
                                             double fps) {
  const auto q = as_array<FloatArray>(site_orientations, "angular_velocity_features", "site_orientations", {-1, -1, 4});
  const py::ssize_t N = q.shape(0);
  const auto yaw = as_array<FloatArray>(root_yaw_rate, "angular_velocity_features", "root_yaw_rate", {N});
  const auto clip = as_array<Int32Array>(clip_index, "angular_velocity_features", "clip_index", {N});
  std::vector<float> out = angular_velocity_rows(q.data(), yaw.data(), clip.data(), static_cast<std::size_t>(N),
                                                 static_cast<std::size_t>(q.shape(1)), sites, fps);
  return owning_array(std::move(out), {N, static_cast<py::ssize_t>(kAngularVelocityFeatures * sites.size())});
}

void bind_graph_config(py::module_& m) {
  py::class_<GraphConfig> cls(m, "GraphConfig", "Settings of the neighbourhood graph (graph.hpp); C++ defaults.");
  cls.def(py::init(&from_kwargs<GraphConfig>), "GraphConfig(**fields): the defaults, with the given fields set.");
  size_field(cls, "window", &GraphConfig::window, "w >= 2 columns");
  size_field(cls, "min_path", &GraphConfig::min_path, "M in [3, w]; 0 means M = w");
  size_field(cls, "max_step", &GraphConfig::max_step, "temporal edge when 1 <= j - i <= max_step");
  size_field(cls, "n_paths", &GraphConfig::n_paths, "best paths reported per frame");
  cls.def_readwrite("accel_edges", &GraphConfig::accel_edges,
                    "acceleration-reconstruction edges on (False: Tautges 2011, temporal edges only)")
      .def_readwrite("threshold", &GraphConfig::threshold, "a reconstruction edge is accepted below this (m/s^2)")
      .def_property(
          "trigger", [](const GraphConfig& c) { return trigger_name(c.trigger); },
          [](GraphConfig& c, const std::string& s) { c.trigger = parse_trigger(s); },
          "'no_path_reaches_min' (the paper) or 'always'")
      .def_property(
          "stencil", [](const GraphConfig& c) { return stencil_name(c.stencil); },
          [](GraphConfig& c, const std::string& s) { c.stencil = parse_stencil(s); }, "'central' or 'backward'")
      .def_readwrite("reconstruction_cost_weight", &GraphConfig::reconstruction_cost_weight,
                     "lambda >= 0: weight of the reconstruction distance in the path cost")
      .def("__repr__", &graph_repr)
      .def("__copy__", [](const GraphConfig& c) { return c; })
      .def("__deepcopy__", [](const GraphConfig& c, const py::dict&) { return c; }, "memo"_a);
}

void bind_solver_config(py::module_& m) {
  py::class_<PoseSolverConfig> cls(m, "PoseSolverConfig", "Weights and iterations of the pose solver (pose_solver.hpp).");
  cls.def(py::init(&from_kwargs<PoseSolverConfig>), "PoseSolverConfig(**fields): the defaults, with the given fields set.")
      .def_readwrite("w_control", &PoseSolverConfig::w_control)
      .def_readwrite("w_prior", &PoseSolverConfig::w_prior)
      .def_readwrite("w_smooth", &PoseSolverConfig::w_smooth);
  size_field(cls, "iterations", &PoseSolverConfig::iterations, "LM iteration cap");
  cls.def_readwrite("damping", &PoseSolverConfig::damping);
  size_field(cls, "pca_components", &PoseSolverConfig::pca_components, "kept PCA components; 0 = all");
  cls.def_readwrite("prior_epsilon", &PoseSolverConfig::prior_epsilon)
      .def_readwrite("smooth_order", &PoseSolverConfig::smooth_order)
      .def_property(
          "stencil", [](const PoseSolverConfig& c) { return stencil_name(c.stencil); },
          [](PoseSolverConfig& c, const std::string& s) { c.stencil = parse_stencil(s); })
      .def_property(
          "control", [](const PoseSolverConfig& c) { return control_name(c.control_source); },
          [](PoseSolverConfig& c, const std::string& s) { c.control_source = parse_control(s); },
          "'given' (default) or 'sequence'")
      .def_readwrite("tolerance", &PoseSolverConfig::tolerance)
      .def("validate", &PoseSolverConfig::validate)
      .def("__repr__", &solver_repr)
      .def("__copy__", [](const PoseSolverConfig& c) { return c; })
      .def("__deepcopy__", [](const PoseSolverConfig& c, const py::dict&) { return c; }, "memo"_a);
}

void bind_reconstructor_config(py::module_& m) {
  py::class_<ReconstructorConfig> cls(m, "ReconstructorConfig", R"doc(
Every setting of the Reconstructor, with the one set of defaults (C++,
reconstructor.hpp). ReconstructorConfig(**fields) sets the given fields.

sensors (rows of a reading), weights (k-NN weight per sensor; [] = 1 each),
k, blend, mode ('select' | 'optimise'), smoothing ('causal' | 'none'),
smoothing_alpha, smoothing_stages, max_gap, feature_lowpass (gains), lowpass_weight,
orientation_weight, orientation_heading (sensors; [] = auto), orientation_window,
angular_velocity_weight, angular_velocity_lowpass, blend_weighting ('kernel' | 'inverse'), blend_sigma, graph (GraphConfig), solver
(PoseSolverConfig).
validate() raises ReconstructionError naming the first bad field.
)doc");
  cls.def(py::init(&from_kwargs<ReconstructorConfig>))
      .def_readwrite("sensors", &ReconstructorConfig::sensors)
      .def_readwrite("weights", &ReconstructorConfig::weights);
  size_field(cls, "k", &ReconstructorConfig::k, "nearest neighbours per frame");
  size_field(cls, "blend", &ReconstructorConfig::blend, "best paths whose poses are blended");
  cls.def_property(
         "mode", [](const ReconstructorConfig& c) { return mode_name(c.mode); },
         [](ReconstructorConfig& c, const std::string& s) { c.mode = parse_mode(s); }, "'select' or 'optimise'")
      .def_property(
          "smoothing", [](const ReconstructorConfig& c) { return smoothing_name(c.smoothing); },
          [](ReconstructorConfig& c, const std::string& s) { c.smoothing = parse_smoothing(s); },
          "live smoothing: 'causal' or 'none'")
      .def_readwrite("smoothing_alpha", &ReconstructorConfig::smoothing_alpha);
  size_field(cls, "smoothing_stages", &ReconstructorConfig::smoothing_stages, "causal filters in series");
  size_field(cls, "max_gap", &ReconstructorConfig::max_gap, "frames a sensor may miss before it is dropped");
  cls.def_readwrite("feature_lowpass", &ReconstructorConfig::feature_lowpass,
                    "gains of the causal low-passes searched with the readings ([] = readings only)")
      .def_readwrite("lowpass_weight", &ReconstructorConfig::lowpass_weight, "weight of each low-passed block")
      .def_readwrite("orientation_weight", &ReconstructorConfig::orientation_weight,
                     "scale of the orientation features (m/s^2 per rotation-matrix entry), with orientations")
      .def_readwrite("orientation_heading", &ReconstructorConfig::orientation_heading,
                     "sensors whose mean heading frames the orientation features ([] = auto: root-node "
                     "sensor, else the ankles, else all)")
      .def_readwrite("angular_velocity_weight", &ReconstructorConfig::angular_velocity_weight,
                     "scale of the angular-velocity features (m/s^2 per rad/s), with angular velocities")
      .def_readwrite("angular_velocity_lowpass", &ReconstructorConfig::angular_velocity_lowpass,
                     "gain in (0, 1] of the angular velocities' causal low-pass (1 = none)")
      .def_property(
          "blend_weighting",
          [](const ReconstructorConfig& c) {
            return std::string(c.blend_weighting == BlendWeighting::kKernel ? "kernel" : "inverse");
          },
          [](ReconstructorConfig& c, const std::string& s) {
            if (s == "kernel")
              c.blend_weighting = BlendWeighting::kKernel;
            else if (s == "inverse")
              c.blend_weighting = BlendWeighting::kInverse;
            else
              throw ReconstructionError("blend_weighting must be 'kernel' or 'inverse', got '" + s + "'");
          },
          "'kernel' exp(-((c - c_min)/blend_sigma)^2) or 'inverse' 1/c")
      .def_readwrite("blend_sigma", &ReconstructorConfig::blend_sigma, "kernel width, m/s^2 of path cost")
      .def_readwrite("local_regression", &ReconstructorConfig::local_regression,
                     "local linear correction of the blend: the fit's ridge (relative); 0 = off")
      .def_readwrite("orientation_local_regression", &ReconstructorConfig::orientation_local_regression,
                     "the same for a stream with orientations")
      .def_readwrite("local_regression_orientation_block", &ReconstructorConfig::local_regression_orientation_block,
                     "with orientations, fit on their feature block only")
      .def_readwrite("local_regression_max_distance", &ReconstructorConfig::local_regression_max_distance,
                     "the correction scaled by min(1, this / d), d its move in standard deviations of the "
                     "candidates' features; 0 = no limit")
      .def_readwrite("local_regression_readings_block", &ReconstructorConfig::local_regression_readings_block,
                     "without orientations, fit on the newest readings' block only")
      .def_readwrite("local_regression_smoothing", &ReconstructorConfig::local_regression_smoothing,
                     "gain of a causal low-pass of the correction (1 = none)")
      .def_readwrite("local_regression_sigma", &ReconstructorConfig::local_regression_sigma,
                     "kernel width of the correction's fit over the paths' costs (0 = blend_sigma)")
      .def_readwrite("smoothing_spread", &ReconstructorConfig::smoothing_spread,
                     "spread-adaptive smoothing: gain alpha s^2/(s^2+d^2), d the blended paths' RMS spread (m); 0 = off")
      .def_readwrite("search_budget", &ReconstructorConfig::search_budget,
                     "k-NN work budget per frame, times the stream's median search work (0 = exact)");
  size_field(cls, "local_regression_paths", &ReconstructorConfig::local_regression_paths,
             "paths the local linear correction's fit runs over (>= 2)");
  size_field(cls, "local_regression_lags", &ReconstructorConfig::local_regression_lags,
             "each path's fitted features averaged over its newest this many nodes (>= 1)");
  size_field(cls, "search_history", &ReconstructorConfig::search_history,
             "searches whose median work sets the search budget (>= 1)");
  size_field(cls, "orientation_window", &ReconstructorConfig::orientation_window,
             "graph window of a stream with orientations (0 = graph.window)");
  cls.def_readwrite("graph", &ReconstructorConfig::graph)
      .def_readwrite("solver", &ReconstructorConfig::solver)
      .def_property_readonly_static(
          "OPTIMISE_CANDIDATES", [](const py::object&) { return ReconstructorConfig::kOptimiseCandidates; })
      .def("validate", &ReconstructorConfig::validate)
      .def("effective", &ReconstructorConfig::effective,
           "The config as used: mode optimise raises graph.n_paths and blend to OPTIMISE_CANDIDATES.")
      .def_static("for_sensors", &ReconstructorConfig::for_sensors, "sensors"_a,
                  "The defaults for a stream of these sensors: the settings that follow their "
                  "number (sensor_count_defaults).")
      .def("__repr__", &config_repr)
      .def("__copy__", [](const ReconstructorConfig& c) { return c; })
      .def("__deepcopy__", [](const ReconstructorConfig& c, const py::dict&) { return c; }, "memo"_a);
  m.def(
      "sensor_count_defaults",
      [](std::size_t n) {
        const SensorCountDefaults d = sensor_count_defaults(n);
        return py::make_tuple(d.alpha, d.stages, d.spread, d.blend_sigma);
      },
      "n_sensors"_a,
      "The defaults that follow the number of sensors (smoothing_alpha, smoothing_stages, "
      "smoothing_spread, blend_sigma) for a stream of n sensors.");
  m.attr("DEFAULT_SENSORS") = py::tuple(py::cast(default_sensors()));
  m.attr("GRAVITY") = py::make_tuple(kGravity[0], kGravity[1], kGravity[2]);
}

}  // namespace

void bind_reconstructor(py::module_& m) {
  m.def("orientation_features", &orientation_rows, "quats"_a, "heading"_a,
        "The Reconstructor's orientation features (feature_filter.hpp) of [T, n, 4] x-first quaternions: "
        "[T, 9 n], each rotation matrix (row-major) in the frame of the mean twist about +Y of the "
        "`heading` sensors (indices).");
  m.def("angular_velocity_features", &angular_velocity_features, "site_orientations"_a, "root_yaw_rate"_a,
        "clip_index"_a, "sites"_a, "fps"_a,
        "The database side of the Reconstructor's angular-velocity features (feature_filter.hpp): each "
        "site's rate in its own frame (rad/s) by the central difference of site_orientations [N, S, 4] "
        "(sensor -> heading frame) within each clip, the heading's turn from root_yaw_rate [N] put back: "
        "[N, 3 len(sites)] float32, before the low-pass.");
  bind_graph_config(m);
  bind_solver_config(m);
  bind_reconstructor_config(m);

  py::class_<PyReconstructor>(m, "Reconstructor", R"doc(
The online pipeline (reconstructor.hpp): k-NN search, neighbourhood graph,
pose synthesis, gap handling, causal smoothing, root dead reckoning.

Reconstructor(database: Database, config: ReconstructorConfig = default)

push(frame [S, 3], orientation [S, 4] = None, angular_velocity [S, 3] = None) -> (rotations [J, 4], root_translation [3],
    joint_positions [J, 3], database_frames [P], cost, path_length,
    reconstructed, sensors (indices), dropped [(sensor, missing)], held)
run(readings [T, S, 3], smoothing=None, on_frame=None, orientations [T, S, 4] = None,
    angular_velocities [T, S, 3] = None) -> dict of rotations [T, J, 4],
    root_translation [T, 3], joint_positions [T, J, 3], database_frames [T],
    costs [T], reconstructed [T], drops [(frame, sensor, missing)]
The GIL is released while C++ works. Not thread-safe: concurrent calls on
one instance raise ReconstructionError.
)doc")
      .def(py::init([](py::object database, const ReconstructorConfig& config) {
             const Database& db = database.cast<const Database&>();
             auto out = std::make_unique<PyReconstructor>();
             out->rec = std::make_unique<Reconstructor>(db, config);
             out->database = std::move(database);
             return out;
           }),
           "database"_a, "config"_a = ReconstructorConfig{})
      .def_static("from_arrays", &from_arrays, "path"_a, "fps"_a, "node_names"_a, "node_parents"_a, "node_offsets"_a,
                  "sites"_a, "arrays"_a, "config"_a = ReconstructorConfig{},
                  "gravity"_a = std::array<double, 3>{kGravity[0], kGravity[1], kGravity[2]},
                  "A Reconstructor over in-memory database arrays (name -> array as in the format doc); sites "
                  "are (name, joint, offset[3], mount[4]).")
      .def("push", &push, "frame"_a, "orientation"_a = py::none(), "angular_velocity"_a = py::none(),
           "Reconstruct one frame [S, 3] (NaN = missing sample); orientation [S, 4] x-first sensor -> world "
           "quaternions adds the orientation features, angular_velocity [S, 3] (rad/s, sensor frame) the "
           "angular-velocity features (the whole stream must have each or not).")
      .def("run", &run, "readings"_a, "smoothing"_a = py::none(), "on_frame"_a = py::none(),
           "orientations"_a = py::none(), "angular_velocities"_a = py::none(),
           "Reconstruct [T, S, 3] readings; smoothing 'causal' | 'none' overrides the live setting for this run; "
           "on_frame(t, pose_tuple) is called after each frame (with the GIL); orientations [T, S, 4] "
           "(sensor -> world quaternions) add the orientation features, angular_velocities [T, S, 3] (rad/s, "
           "sensor frame) the angular-velocity features.")
      .def(
          "reset",
          [](PyReconstructor& r) {
            py::gil_scoped_release release;
            r.rec->reset();
          },
          "Forget the stream (windows, filter, gaps, root, counters).")
      .def(
          "prepare",
          [](PyReconstructor& r, const std::vector<std::size_t>& sensors, bool orientations, bool angular_velocities) {
            py::gil_scoped_release release;
            r.rec->prepare(sensors, orientations, angular_velocities);
          },
          "sensors"_a, "orientations"_a = false, "angular_velocities"_a = false,
          "Build the search of a sensor subset (ascending indices into config.sensors) now; the one "
          "call that may run on another thread beside push().")
      .def_property_readonly("stats", [](const PyReconstructor& r) { return stats_dict(r.rec->stats()); },
                             "Counters since reset: the graphs' (Table 1, summed over sensor subsets) and "
                             "mean seconds per frame of search, graph and pose synthesis.")
      .def_property_readonly("config", [](const PyReconstructor& r) { return r.rec->config(); },
                             "The effective config (a copy).")
      .def_property_readonly("active_sensors", [](const PyReconstructor& r) { return r.rec->active_sensors(); },
                             "Indices of the sensors currently searched.")
      .def_property_readonly("n_nodes", [](const PyReconstructor& r) { return r.rec->n_nodes(); })
      .def_property_readonly("database", [](const PyReconstructor& r) { return r.database; })
      .def("__repr__", [](const PyReconstructor& r) { return "<sparsemocap._core.Reconstructor " + config_repr(r.rec->config()) + ">"; });
}

}  // namespace sparsemocap::bindings
