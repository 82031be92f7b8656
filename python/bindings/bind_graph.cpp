// sparsemocap._core.NeighbourhoodGraph and GraphPath: the online lazy
// neighbourhood graph with acceleration-reconstruction edges
// (cpp/include/sparsemocap/graph.hpp, accel_reconstruction.hpp).
// Kinematics arrays: float32 / int32 C-contiguous input is used in place
// (zero-copy); anything else is converted once. Either way the graph object
// keeps the arrays alive. The GIL is released while the graph works; a mutex
// serialises calls on one graph from several Python threads.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "array_helpers.hpp"
#include "bindings.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/graph.hpp"

namespace py = pybind11;
using namespace pybind11::literals;

namespace sparsemocap::bindings {

namespace {

/// The graph, the arrays its kinematics view points into, and a lock.
struct PyGraph {
  std::vector<py::object> keep_alive;
  std::unique_ptr<NeighbourhoodGraph> graph;
  std::mutex mutex;
};

/// One reported path, as handed to Python.
struct PyPath {
  py::array_t<std::int64_t> nodes;
  double cost = 0.0;
  std::size_t length = 0;
  std::size_t n_temporal = 0;
  std::size_t n_reconstructed = 0;
  bool reaches_min_path = false;
  std::size_t slot = 0;
};

/// Locks the graph with the GIL released (so that a thread waiting for the
/// lock never holds the GIL); the GIL is held again on return.
std::unique_lock<std::mutex> lock_graph(PyGraph& g) {
  std::unique_lock<std::mutex> lock(g.mutex, std::defer_lock);
  py::gil_scoped_release release;
  lock.lock();
  return lock;
}

std::unique_ptr<PyGraph> make_graph(const py::object& clip_index, const py::object& site_positions,
                                    const py::object& site_orientations, const py::object& root_velocity,
                                    const py::object& root_height, const py::object& root_yaw_rate, double fps,
                                    const std::vector<std::int64_t>& sites,
                                    const std::optional<std::vector<float>>& weights, std::int64_t window,
                                    const std::optional<std::int64_t>& min_path, std::int64_t max_step,
                                    std::int64_t n_paths, bool accel_edges, double threshold,
                                    const std::string& trigger, const std::string& stencil,
                                    double reconstruction_cost_weight) {
  auto g = std::make_unique<PyGraph>();
  KinematicsView view;
  view.fps = static_cast<float>(fps);

  if (clip_index.is_none()) throw InvalidArgument("NeighbourhoodGraph: clip_index is required");
  const Int32Array clips = Int32Array::ensure(clip_index);
  if (!clips) throw py::error_already_set();
  check_shape(clips, "NeighbourhoodGraph", "clip_index", {-1});
  const py::ssize_t n = clips.shape(0);
  view.n_frames = static_cast<std::size_t>(n);
  view.clip_index = clips.data();
  g->keep_alive.push_back(clips);

  // The sensor kinematics (optional when reconstruction is off).
  const py::object* objs[5] = {&site_positions, &site_orientations, &root_velocity, &root_height, &root_yaw_rate};
  const char* names[5] = {"site_positions", "site_orientations", "root_velocity", "root_height", "root_yaw_rate"};
  const float* ptrs[5] = {nullptr, nullptr, nullptr, nullptr, nullptr};
  py::ssize_t n_sites = -1;
  for (int a = 0; a < 5; ++a) {
    if (objs[a]->is_none()) continue;
    FloatArray arr = FloatArray::ensure(*objs[a]);
    if (!arr) throw py::error_already_set();
    if (a == 0) {
      check_shape(arr, "NeighbourhoodGraph", names[a], {n, -1, 3});
      n_sites = arr.shape(1);
    } else if (a == 1) {
      check_shape(arr, "NeighbourhoodGraph", names[a], {n, n_sites, 4});
      n_sites = arr.shape(1);
    } else if (a == 2) {
      check_shape(arr, "NeighbourhoodGraph", names[a], {n, 3});
    } else {
      check_shape(arr, "NeighbourhoodGraph", names[a], {n});
    }
    ptrs[a] = arr.data();
    g->keep_alive.push_back(arr);
  }
  view.n_sites = n_sites < 0 ? 0 : static_cast<std::size_t>(n_sites);
  view.site_positions = ptrs[0];
  view.site_orientations = ptrs[1];
  view.root_velocity = ptrs[2];
  view.root_height = ptrs[3];
  view.root_yaw_rate = ptrs[4];

  std::vector<std::size_t> site_list;
  for (std::int64_t s : sites) {
    if (s < 0) throw InvalidArgument("NeighbourhoodGraph: site index " + std::to_string(s) + " is negative");
    site_list.push_back(static_cast<std::size_t>(s));
  }
  auto positive = [](std::int64_t v, const char* name) {
    if (v < 0) throw InvalidArgument(std::string("NeighbourhoodGraph: ") + name + " must be >= 0");
    return static_cast<std::size_t>(v);
  };
  GraphConfig cfg;
  cfg.window = positive(window, "window");
  cfg.min_path = min_path ? positive(*min_path, "min_path") : 0;
  if (min_path && *min_path == 0)
    throw InvalidArgument("NeighbourhoodGraph: min_path must be in [3, window] (None = window), got 0");
  cfg.max_step = positive(max_step, "max_step");
  cfg.n_paths = positive(n_paths, "n_paths");
  cfg.accel_edges = accel_edges;
  cfg.threshold = static_cast<float>(threshold);
  cfg.trigger = parse_trigger(trigger);
  cfg.stencil = parse_stencil(stencil);
  cfg.reconstruction_cost_weight = static_cast<float>(reconstruction_cost_weight);
  std::vector<float> w = weights ? *weights : std::vector<float>{};
  {
    py::gil_scoped_release release;
    g->graph = std::make_unique<NeighbourhoodGraph>(view, std::move(site_list), std::move(w), cfg);
  }
  return g;
}

py::list push(PyGraph& g, const py::array& indices, const py::object& distances, const py::object& measured) {
  const char kind = indices.dtype().kind();
  if (kind != 'i' && kind != 'u')
    throw InvalidArgument(std::string("NeighbourhoodGraph.push: indices must be integers, got dtype '") +
                          std::string(py::str(indices.dtype())) + "'");
  const Int64Array idx = Int64Array::ensure(indices);
  const FloatArray dist = FloatArray::ensure(distances);
  if (!idx || !dist) throw py::error_already_set();
  if (idx.ndim() != 1 || dist.ndim() != 1 || idx.shape(0) != dist.shape(0))
    throw InvalidArgument("NeighbourhoodGraph.push: indices and distances must be 1-D arrays of the same "
                          "length, got " + shape_of(idx) + " and " + shape_of(dist));
  std::optional<FloatArray> meas;
  const std::size_t n_comp = 3 * g.graph->n_sensors();
  if (!measured.is_none()) {
    meas = FloatArray::ensure(measured);
    if (!*meas) throw py::error_already_set();
    if (meas->ndim() != 1 || static_cast<std::size_t>(meas->shape(0)) != n_comp)
      throw InvalidArgument("NeighbourhoodGraph.push: measured must have shape (" + std::to_string(n_comp) +
                            ",) (3 values per sensor), got " + shape_of(*meas));
  }
  const std::int64_t* ip = idx.data();
  const float* dp = dist.data();
  const float* mp = meas ? meas->data() : nullptr;
  const auto k = static_cast<std::size_t>(idx.shape(0));

  std::unique_lock<std::mutex> lock(g.mutex, std::defer_lock);
  {
    py::gil_scoped_release release;
    lock.lock();
    g.graph->push(ip, dp, k, mp);
  }
  const FrameResult& r = g.graph->last();
  py::list out;
  for (std::size_t p = 0; p < r.paths.size(); ++p) {
    const GraphPath& gp = r.paths[p];
    PyPath path;
    path.nodes = py::array_t<std::int64_t>(static_cast<py::ssize_t>(gp.length), r.path_nodes(p));
    path.cost = gp.cost;
    path.length = gp.length;
    path.n_temporal = gp.n_temporal;
    path.n_reconstructed = gp.n_reconstructed;
    path.reaches_min_path = gp.reaches_min_path;
    path.slot = gp.slot;
    out.append(py::cast(std::move(path)));
  }
  return out;
}

py::dict stats_dict(const GraphStats& s) {
  py::dict d;
  d["frames"] = s.frames;
  d["reconstructed_frames"] = s.reconstructed_frames;
  d["ratio"] = s.ratio();
  d["reconstructed_paths"] = s.reconstructed_paths;
  d["reconstructed_edges"] = s.reconstructed_edges;
  d["frames_with_reconstructed_edges"] = s.frames_with_reconstructed_edges;
  d["reconstructed_path_edges"] = s.reconstructed_path_edges;
  d["frames_reaching_min_path"] = s.frames_reaching_min_path;
  return d;
}

const AccelReconstructor& reconstructor(const PyGraph& g) {
  const AccelReconstructor* r = g.graph->reconstructor();
  if (r == nullptr) throw InvalidArgument("NeighbourhoodGraph: reconstruction is off (accel_edges=False)");
  return *r;
}

}  // namespace

void bind_graph(py::module_& m) {
  py::class_<PyPath>(m, "GraphPath", "One path of the neighbourhood graph ending in the newest column.")
      .def_readonly("nodes", &PyPath::nodes, "Database frames, oldest first (int64 [length]).")
      .def_readonly("cost", &PyPath::cost, "Mean cost: (sum of node distances [+ lambda * edge distances]) / length.")
      .def_readonly("length", &PyPath::length, "Nodes on the path (<= window).")
      .def_readonly("n_temporal", &PyPath::n_temporal, "Temporal edges on the path.")
      .def_readonly("n_reconstructed", &PyPath::n_reconstructed, "Acceleration-reconstruction edges on the path.")
      .def_readonly("reaches_min_path", &PyPath::reaches_min_path,
                    "length >= min_path; False when the frame had no such path and the longest are reported.")
      .def_readonly("slot", &PyPath::slot, "Position of its last node among the pushed hits.")
      .def("__repr__", [](const PyPath& p) {
        return "<GraphPath length=" + std::to_string(p.length) + " cost=" + std::to_string(p.cost) +
               " temporal=" + std::to_string(p.n_temporal) + " reconstructed=" + std::to_string(p.n_reconstructed) +
               (p.reaches_min_path ? "" : " short") + ">";
      });

  py::class_<PyGraph>(m, "NeighbourhoodGraph", R"doc(
Online lazy neighbourhood graph (Tautges et al. 2011) with acceleration-
reconstruction edges (Cui et al. 2017). One graph per sensor stream.

NeighbourhoodGraph(clip_index, site_positions, site_orientations,
    root_velocity, root_height, root_yaw_rate, fps, sites, weights=None,
    window=8, min_path=None, max_step=2, n_paths=16, accel_edges=True,
    threshold=inf, trigger="no_path_reaches_min", stencil="central",
    reconstruction_cost_weight=0.0)

The arrays are the database's sensor kinematics (docs/database-format.md):
clip_index int32 [N], site_positions float32 [N, S, 3], site_orientations
float32 [N, S, 4] (x y z w), root_velocity [N, 3], root_height [N],
root_yaw_rate [N]. float32/int32 C-contiguous arrays (e.g. memory-mapped
database arrays) are used in place and kept alive. The five sensor arrays
may be None when accel_edges=False.
sites: indices into the S sites of the query's sensors, in query order;
weights: their k-NN weights (None = 1).
window w >= 2; min_path M in [3, w] (None = w); temporal edge when the two
frames share a clip and 1 <= j - i <= max_step; n_paths best paths per frame;
accel_edges=False gives the Tautges baseline; a reconstruction edge is
accepted when its distance (m/s^2, the k-NN metric) is < threshold;
trigger "no_path_reaches_min" (the paper) or "always"; stencil "central"
(compare with the previous reading) or "backward" (with the current one).
Raises InvalidArgumentError (a ValueError) on bad shapes or settings.
)doc")
      .def(py::init(&make_graph), "clip_index"_a, "site_positions"_a, "site_orientations"_a, "root_velocity"_a,
           "root_height"_a, "root_yaw_rate"_a, "fps"_a, "sites"_a, "weights"_a = py::none(), "window"_a = 8,
           "min_path"_a = py::none(), "max_step"_a = GraphConfig{}.max_step, "n_paths"_a = GraphConfig{}.n_paths, "accel_edges"_a = true,
           "threshold"_a = std::numeric_limits<double>::infinity(), "trigger"_a = "no_path_reaches_min",
           "stencil"_a = "central", "reconstruction_cost_weight"_a = 0.0)
      .def("push", &push, "indices"_a, "distances"_a, "measured"_a = py::none(), R"doc(
Push the k hits of the reading s^t and s^t itself; returns the best paths
ending at this frame (list of GraphPath, best first).

indices: int [k] database frames; distances: float [k] (k-NN distances);
measured: float32 [3 * n_sensors], the query vector (required when
accel_edges=True). The GIL is released while the graph works.
)doc")
      .def(
          "reset",
          [](PyGraph& g) {
            auto lock = lock_graph(g);
            g.graph->reset();
          },
          "Empty the window and the counters.")
      .def_property_readonly(
          "stats",
          [](PyGraph& g) {
            auto lock = lock_graph(g);
            return stats_dict(g.graph->stats());
          },
          "Counters since construction / reset (the paper's Table 1): frames, reconstructed_frames "
          "(reconstruction needed), ratio, reconstructed_paths (frames whose best path has a "
          "reconstruction edge), reconstructed_edges (accepted), frames_with_reconstructed_edges, "
          "reconstructed_path_edges (sum over frames of the best path's reconstruction edges), "
          "frames_reaching_min_path.")
      .def_property_readonly(
          "last_frame",
          [](PyGraph& g) {
            auto lock = lock_graph(g);
            const FrameResult& r = g.graph->last();
            py::dict d;
            d["reconstruction_triggered"] = r.reconstruction_triggered;
            d["reconstructed_edges"] = r.reconstructed_edges;
            d["any_reaches_min_path"] = r.any_reaches_min_path;
            d["temporal_nodes"] = r.temporal_nodes;
            return d;
          },
          "What the last push did: reconstruction_triggered, reconstructed_edges, any_reaches_min_path, "
          "temporal_nodes.")
      .def(
          "specific_force",
          [](PyGraph& g, std::int64_t i, std::int64_t j) {
            const AccelReconstructor& r = reconstructor(g);
            py::array_t<float> out({static_cast<py::ssize_t>(r.n_sensors()), py::ssize_t{3}});
            float* p = out.mutable_data();
            {
              py::gil_scoped_release release;
              r.specific_force(i, j, p);
            }
            return out;
          },
          "i"_a, "j"_a,
          "Re-simulated specific force [n_sensors, 3] (sensor frames) of the frames (pred(i), i, j), at the "
          "stencil's time.")
      .def(
          "reconstruction_distance",
          [](PyGraph& g, std::int64_t i, std::int64_t j, const FloatArray& measured) {
            const AccelReconstructor& r = reconstructor(g);
            if (measured.ndim() != 1 || static_cast<std::size_t>(measured.shape(0)) != r.n_components())
              throw InvalidArgument("NeighbourhoodGraph.reconstruction_distance: measured must have shape (" +
                                    std::to_string(r.n_components()) + ",), got " + shape_of(measured));
            return r.distance(i, j, measured.data());
          },
          "i"_a, "j"_a, "measured"_a,
          "Weighted distance of specific_force(i, j) to a reading (s^{t-1} for the central stencil, s^t for "
          "the backward one).")
      .def_property_readonly("window", [](const PyGraph& g) { return g.graph->config().window; })
      .def_property_readonly("min_path", [](const PyGraph& g) { return g.graph->config().min_path; })
      .def_property_readonly("max_step", [](const PyGraph& g) { return g.graph->config().max_step; })
      .def_property_readonly("n_paths", [](const PyGraph& g) { return g.graph->config().n_paths; })
      .def_property_readonly("accel_edges", [](const PyGraph& g) { return g.graph->config().accel_edges; })
      .def_property_readonly("threshold", [](const PyGraph& g) { return g.graph->config().threshold; })
      .def_property_readonly("trigger", [](const PyGraph& g) { return trigger_name(g.graph->config().trigger); })
      .def_property_readonly("stencil", [](const PyGraph& g) { return stencil_name(g.graph->config().stencil); })
      .def_property_readonly("reconstruction_cost_weight",
                             [](const PyGraph& g) { return g.graph->config().reconstruction_cost_weight; })
      .def_property_readonly("sites", [](const PyGraph& g) { return g.graph->sites(); })
      .def_property_readonly("weights", [](const PyGraph& g) { return g.graph->weights(); })
      .def_property_readonly("n_sensors", [](const PyGraph& g) { return g.graph->n_sensors(); })
      .def_property_readonly(
          "size",
          [](PyGraph& g) {
            auto lock = lock_graph(g);
            return g.graph->size();
          },
          "Columns currently in the window.")
      .def_property_readonly(
          "state_bytes",
          [](PyGraph& g) {
            auto lock = lock_graph(g);
            return g.graph->state_bytes();
          },
          "Bytes reserved by the window state and scratch buffers.")
      .def("__repr__", [](const PyGraph& g) {
        const GraphConfig& c = g.graph->config();
        return "<sparsemocap._core.NeighbourhoodGraph window=" + std::to_string(c.window) +
               " min_path=" + std::to_string(c.min_path) + " max_step=" + std::to_string(c.max_step) +
               " n_paths=" + std::to_string(c.n_paths) + " accel_edges=" + (c.accel_edges ? "True" : "False") + ">";
      });
}

}  // namespace sparsemocap::bindings
