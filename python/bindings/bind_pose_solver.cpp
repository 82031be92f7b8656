// sparsemocap._core.PoseSolver: energy-minimisation pose synthesis
// (cpp/include/sparsemocap/pose_solver.hpp, skeleton_kinematics.hpp).
// Arrays are converted to float64 copies with the GIL held; the solve runs
// with the GIL released; a mutex serialises calls on one solver.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "array_helpers.hpp"
#include "bindings.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/pose_solver.hpp"

namespace py = pybind11;
using namespace pybind11::literals;

namespace sparsemocap::bindings {

namespace {

struct PySolver {
  std::unique_ptr<PoseSolver> solver;
  std::mutex mutex;
};

/// float64 C-contiguous copy of `obj`, checked against `shape` (-1 = any).
DoubleArray as_doubles(const py::object& obj, const char* name, std::initializer_list<py::ssize_t> shape) {
  return as_array<DoubleArray>(obj, "PoseSolver", name, shape);
}

std::unique_ptr<PySolver> make_solver(const py::object& parents, const py::object& offsets,
                                      const std::vector<std::int64_t>& site_joints, const py::object& site_offsets,
                                      const py::object& site_mounts, const std::optional<std::vector<double>>& weights,
                                      double fps, double w_control, double w_prior, double w_smooth,
                                      std::int64_t iterations, double damping, std::int64_t pca_components,
                                      double prior_epsilon, int smooth_order, const std::string& stencil,
                                      double tolerance, const std::string& control) {
  const auto par = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>::ensure(parents);
  if (!par) throw py::error_already_set();
  if (par.ndim() != 1) throw InvalidArgument("PoseSolver: parents must be 1-D, got shape " + shape_of(par));
  const py::ssize_t nj = par.shape(0);
  const DoubleArray off = as_doubles(offsets, "offsets", {nj, 3});
  const auto ns = static_cast<py::ssize_t>(site_joints.size());
  const DoubleArray so = as_doubles(site_offsets, "site_offsets", {ns, 3});
  const DoubleArray sm = as_doubles(site_mounts, "site_mounts", {ns, 4});
  std::vector<std::int64_t> p(par.data(), par.data() + nj);
  std::vector<double> o(off.data(), off.data() + 3 * nj);
  std::vector<SiteDefinition> sites;
  for (py::ssize_t s = 0; s < ns; ++s) {
    const std::int64_t j = site_joints[static_cast<std::size_t>(s)];
    if (j < 0) throw InvalidArgument("PoseSolver: site " + std::to_string(s) + " has a negative joint index");
    SiteDefinition d;
    d.joint = static_cast<std::size_t>(j);
    const double* a = so.data() + 3 * s;
    const double* q = sm.data() + 4 * s;
    d.offset = {a[0], a[1], a[2]};
    d.mount = {q[0], q[1], q[2], q[3]};
    sites.push_back(d);
  }
  PoseSolverConfig cfg;
  cfg.w_control = w_control;
  cfg.w_prior = w_prior;
  cfg.w_smooth = w_smooth;
  cfg.iterations = non_negative(iterations, "PoseSolver", "iterations");
  cfg.damping = damping;
  cfg.pca_components = non_negative(pca_components, "PoseSolver", "pca_components");
  cfg.prior_epsilon = prior_epsilon;
  cfg.smooth_order = smooth_order;
  cfg.stencil = parse_stencil(stencil);
  cfg.tolerance = tolerance;
  cfg.control_source = parse_control(control);
  std::vector<std::size_t> used(sites.size());
  for (std::size_t s = 0; s < used.size(); ++s) used[s] = s;
  auto out = std::make_unique<PySolver>();
  std::vector<double> w = weights ? *weights : std::vector<double>{};
  SkeletonKinematics skel(std::move(p), std::move(o), std::move(sites));
  out->solver = std::make_unique<PoseSolver>(std::move(skel), std::move(used), std::move(w), fps, cfg);
  return out;
}

py::dict terms_dict(const EnergyTerms& e) {
  py::dict d;
  d["total"] = e.total();
  d["control"] = e.control;
  d["prior"] = e.prior;
  d["smooth"] = e.smooth;
  d["control_distance"] = e.control_distance;
  return d;
}

py::tuple solve(PySolver& s, const py::object& candidates, const py::object& candidate_weights,
                const py::object& previous, const py::object& root_velocity, double yaw_rate, double height,
                const py::object& measured, const py::object& root_acceleration,
                const py::object& site_accelerations) {
  PoseSolver& solver = *s.solver;
  const auto nj = static_cast<py::ssize_t>(solver.skeleton().n_nodes());
  const auto nsens = static_cast<py::ssize_t>(solver.n_sensors());
  DoubleArray cand = DoubleArray::ensure(candidates);
  if (!cand) throw py::error_already_set();
  if (cand.ndim() == 2) cand = as_doubles(cand.attr("reshape")(1, cand.shape(0), cand.shape(1)), "candidates", {1, nj, 4});
  cand = as_doubles(cand, "candidates", {-1, nj, 4});
  const py::ssize_t k = cand.shape(0);
  if (k == 0) throw InvalidArgument("PoseSolver: no candidate poses given (candidates has shape " + shape_of(cand) + ")");
  std::optional<DoubleArray> cw, prev;
  if (!candidate_weights.is_none()) cw = as_doubles(candidate_weights, "candidate_weights", {k});
  if (!previous.is_none()) prev = as_doubles(previous, "previous", {2, nj, 4});
  const DoubleArray vel = as_doubles(root_velocity, "root_velocity", {3});
  DoubleArray meas = DoubleArray::ensure(measured);
  if (!meas) throw py::error_already_set();
  if (!(meas.ndim() == 2 && meas.shape(0) == nsens && meas.shape(1) == 3) &&
      !(meas.ndim() == 1 && meas.shape(0) == 3 * nsens))
    throw InvalidArgument("PoseSolver: measured must have shape (" + std::to_string(nsens) + ", 3) or (" +
                          std::to_string(3 * nsens) + ",), got " + shape_of(meas));
  RootMotion root;
  root.velocity = {vel.data()[0], vel.data()[1], vel.data()[2]};
  root.yaw_rate = yaw_rate;
  root.height = height;
  if (!root_acceleration.is_none()) {
    const DoubleArray acc = as_doubles(root_acceleration, "root_acceleration", {3});
    root.has_acceleration = true;
    root.acceleration = {acc.data()[0], acc.data()[1], acc.data()[2]};
  }
  std::optional<DoubleArray> sacc;
  if (!site_accelerations.is_none()) {
    sacc = DoubleArray::ensure(site_accelerations);
    if (!*sacc) throw py::error_already_set();
    if (sacc->size() != 3 * nsens)
      throw InvalidArgument("PoseSolver: site_accelerations must have shape (" + std::to_string(nsens) +
                            ", 3), got " + shape_of(*sacc));
  }
  const double* sap = sacc ? sacc->data() : nullptr;
  py::array_t<double> pose({nj, py::ssize_t{4}});
  double* out = pose.mutable_data();
  const double* cp = cand.data();
  const double* wp = cw ? cw->data() : nullptr;
  const double* pp = prev ? prev->data() : nullptr;
  const double* mp = meas.data();
  PoseSolveInfo info;
  {
    py::gil_scoped_release release;
    std::lock_guard<std::mutex> lock(s.mutex);
    info = solver.solve(cp, wp, static_cast<std::size_t>(k), pp, root, mp, out, sap);
  }
  py::dict d;
  d["energy_before"] = info.before.total();
  d["energy_after"] = info.after.total();
  d["before"] = terms_dict(info.before);
  d["after"] = terms_dict(info.after);
  d["iterations"] = info.iterations;
  d["accepted"] = info.accepted;
  d["control_active"] = info.control_active;
  d["smooth_active"] = info.smooth_active;
  d["n_parameters"] = info.n_parameters;
  d["n_components"] = info.n_components;
  d["damping"] = info.damping;
  d["energy_history"] = info.energy_history;
  return py::make_tuple(pose, d);
}

py::dict forward_kinematics(const PySolver& s, const py::object& pose_obj) {
  const SkeletonKinematics& sk = s.solver->skeleton();
  const auto nj = static_cast<py::ssize_t>(sk.n_nodes());
  const auto ns = static_cast<py::ssize_t>(sk.n_sites());
  const DoubleArray pose = as_doubles(pose_obj, "pose", {nj, 4});
  for (py::ssize_t i = 0; i < 4 * nj; ++i)
    if (!std::isfinite(pose.data()[i])) throw InvalidArgument("PoseSolver.forward_kinematics: pose holds a non-finite value");
  PoseKinematics k;
  {
    py::gil_scoped_release release;
    sk.forward(pose.data(), k);
  }
  py::array_t<double> pos({nj, py::ssize_t{3}}), ori({nj, py::ssize_t{4}});
  py::array_t<double> spos({ns, py::ssize_t{3}}), sori({ns, py::ssize_t{4}});
  auto put3 = [](double* d, const kin::Vec3& v) { d[0] = v.x, d[1] = v.y, d[2] = v.z; };
  auto put4 = [](double* d, const kin::Quat& q) { d[0] = q.x, d[1] = q.y, d[2] = q.z, d[3] = q.w; };
  for (py::ssize_t j = 0; j < nj; ++j) {
    put3(pos.mutable_data() + 3 * j, k.positions[static_cast<std::size_t>(j)]);
    put4(ori.mutable_data() + 4 * j, k.orientations[static_cast<std::size_t>(j)]);
  }
  for (py::ssize_t j = 0; j < ns; ++j) {
    put3(spos.mutable_data() + 3 * j, k.site_positions[static_cast<std::size_t>(j)]);
    put4(sori.mutable_data() + 4 * j, k.site_orientations[static_cast<std::size_t>(j)]);
  }
  py::dict d;
  d["positions"] = pos;
  d["orientations"] = ori;
  d["site_positions"] = spos;
  d["site_orientations"] = sori;
  return d;
}

}  // namespace

void bind_pose_solver(py::module_& m) {
  py::class_<PySolver>(m, "PoseSolver", R"doc(
Energy-minimisation pose synthesis (Tautges et al. 2011; DESIGN.md 1.4 5b).
One solver per sensor stream: it keeps the last two outputs, their root
motion and the last reading.

PoseSolver(parents, offsets, site_joints, site_offsets, site_mounts,
    weights=None, fps=30.0, *, w_control=0.03, w_prior=1.0, w_smooth=3.0,
    iterations=5, damping=1e-3, pca_components=0, prior_epsilon=1e-2,
    smooth_order=1, stencil="central", tolerance=1e-4, control="given")

parents int [J] (topological, -1 for node 0); offsets [J, 3] metres in the
parent frame; the used sensors: site_joints [S] node indices, site_offsets
[S, 3], site_mounts [S, 4] (x y z w, sensor -> node), in the order of a
reading's rows; weights [S] the k-NN weights (None = 1); fps of the stream.

E = w_control * sum_s w_s |R^T (p'' - g) - s|^2        (m/s^2)^2
  + w_prior   * (x - ybar)^T (C_m + eps I)^-1 (x - ybar)  (local weighted PCA)
  + w_smooth  * sum_j |log(r_j^-1 q_j)|^2                (rad^2)
over x = rotation vectors of the free joints relative to the candidates'
weighted Karcher mean. control "given" (default): p'' = the site_accelerations
passed to solve() (heading frame of t), R = the sensor orientations of the
pose at t, s = s^t; without site_accelerations the term is off.
control "sequence": p'' of the output sequence (t-2, t-1, t); stencil
"central" compares it with the previous reading s^{t-1} in the sensor frame
of t-1, "backward" with s^t in the frame of t. pca_components 0 keeps all;
smooth_order 1 penalises joint angular velocity, 2 angular acceleration.
Levenberg-Marquardt with analytic Jacobians, at most `iterations` steps.
Raises InvalidArgumentError (a ValueError) on bad shapes or settings.
)doc")
      .def(py::init(&make_solver), "parents"_a, "offsets"_a, "site_joints"_a, "site_offsets"_a, "site_mounts"_a,
           "weights"_a = py::none(), "fps"_a = 30.0, py::kw_only(), "w_control"_a = PoseSolverConfig{}.w_control,
           "w_prior"_a = PoseSolverConfig{}.w_prior, "w_smooth"_a = PoseSolverConfig{}.w_smooth,
           "iterations"_a = static_cast<std::int64_t>(PoseSolverConfig{}.iterations),
           "damping"_a = PoseSolverConfig{}.damping,
           "pca_components"_a = static_cast<std::int64_t>(PoseSolverConfig{}.pca_components),
           "prior_epsilon"_a = PoseSolverConfig{}.prior_epsilon, "smooth_order"_a = PoseSolverConfig{}.smooth_order,
           "stencil"_a = "central", "tolerance"_a = PoseSolverConfig{}.tolerance,
           "control"_a = control_name(PoseSolverConfig{}.control_source))
      .def("solve", &solve, "candidates"_a, "candidate_weights"_a, "previous"_a, "root_velocity"_a, "yaw_rate"_a,
           "height"_a, "measured"_a, "root_acceleration"_a = py::none(), "site_accelerations"_a = py::none(), R"doc(
Solve the pose of frame t and append it to the history.

candidates [K, J, 4] (or [J, 4]) float64/float32 local x-first quaternions,
root rotation in the heading frame; candidate_weights [K] (None = equal);
previous [2, J, 4] the output poses of t-2, t-1 (None = this solver's own
last two outputs); root_velocity [3] m/s in the heading frame, yaw_rate
rad/s, height m: the root motion of frame t (e.g. the candidates' weighted
mean); measured [S, 3] the reading s^t of the sensors (always the current
one; NaN rows = missing sensor); root_acceleration [3] (heading frame, e.g.
the candidates' weighted mean free acceleration of the root site) replaces
the root's second difference in the "sequence" control; site_accelerations
[S, 3] (heading frame of t, e.g. the candidates' weighted mean free
acceleration of each used site) feed the "given" control. Returns (pose [J, 4] float64, info) with
info: energy_before, energy_after, before / after (dicts of total, control,
prior, smooth, control_distance), iterations, accepted, control_active,
smooth_active, n_parameters, n_components, damping, energy_history.
The GIL is released while solving.
)doc")
      .def(
          "reset",
          [](PySolver& s) {
            py::gil_scoped_release release;
            std::lock_guard<std::mutex> lock(s.mutex);
            s.solver->reset();
          },
          "Forget the history (a new stream).")
      .def("forward_kinematics", &forward_kinematics, "pose"_a, R"doc(
Forward kinematics of one pose [J, 4] (root at the origin): dict of
positions [J, 3], orientations [J, 4], site_positions [S, 3] and
site_orientations [S, 4] (sensor -> frame of the root rotation: the heading
frame for a heading-frame root rotation).
)doc")
      .def_property_readonly("history_length",
                             [](PySolver& s) {
                               std::lock_guard<std::mutex> lock(s.mutex);
                               return s.solver->history_length();
                             })
      .def_property_readonly("n_nodes", [](const PySolver& s) { return s.solver->skeleton().n_nodes(); })
      .def_property_readonly("n_sensors", [](const PySolver& s) { return s.solver->n_sensors(); })
      .def_property_readonly("fps", [](const PySolver& s) { return s.solver->fps(); })
      .def_property_readonly("weights", [](const PySolver& s) { return s.solver->weights(); })
      .def_property_readonly("config",
                             [](const PySolver& s) {
                               const PoseSolverConfig& c = s.solver->config();
                               py::dict d;
                               d["w_control"] = c.w_control;
                               d["w_prior"] = c.w_prior;
                               d["w_smooth"] = c.w_smooth;
                               d["iterations"] = c.iterations;
                               d["damping"] = c.damping;
                               d["pca_components"] = c.pca_components;
                               d["prior_epsilon"] = c.prior_epsilon;
                               d["smooth_order"] = c.smooth_order;
                               d["stencil"] = stencil_name(c.stencil);
                               d["tolerance"] = c.tolerance;
                               d["control"] = control_name(c.control_source);
                               return d;
                             })
      .def("__repr__", [](const PySolver& s) {
        const PoseSolverConfig& c = s.solver->config();
        return "<sparsemocap._core.PoseSolver nodes=" + std::to_string(s.solver->skeleton().n_nodes()) +
               " sensors=" + std::to_string(s.solver->n_sensors()) + " w_control=" + std::to_string(c.w_control) +
               " w_prior=" + std::to_string(c.w_prior) + " w_smooth=" + std::to_string(c.w_smooth) +
               " stencil=" + stencil_name(c.stencil) + ">";
      });
}

}  // namespace sparsemocap::bindings
