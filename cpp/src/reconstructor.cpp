// sparsemocap::Reconstructor (reconstructor.hpp): the per-frame pipeline
// that python/sparsemocap/reconstruction.py ran in Python before (the frozen
// copy bench/reference_reconstruction.py is the reference it is tested
// against, tests/python/test_reconstructor_parity.py).
#include "sparsemocap/reconstructor.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <map>
#include <mutex>
#include <tuple>
#include <string>
#include <utility>

#include "geometry.hpp"
#include "local_regression.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/feature_filter.hpp"
#include "sparsemocap/knn.hpp"

namespace sparsemocap {

const std::vector<std::string>& default_sensors() {
  static const std::vector<std::string> sensors{"lwrist", "rwrist", "lankle", "rankle"};
  return sensors;
}

double default_sensor_weight(const std::string& sensor) {
  return sensor == "lankle" || sensor == "rankle" ? 2.0 : 1.0;
}

GraphConfig default_reconstructor_graph() {
  GraphConfig g;
  g.n_paths = 64;
  return g;
}

SensorCountDefaults sensor_count_defaults(std::size_t n_sensors) {
  if (n_sensors == 1) return {0.6, 3, 0.3, 2.0};
  if (n_sensors == 2) return {0.5, 2, 0.3, 2.0};
  return {};
}

namespace {

[[noreturn]] void bad_field(const std::string& field, const std::string& why) {
  throw ReconstructionError("ReconstructorConfig." + field + ": " + why);
}

std::string list_text(const std::vector<std::string>& names) {
  std::string s = "[";
  for (std::size_t i = 0; i < names.size(); ++i) s += (i ? ", '" : "'") + names[i] + "'";
  return s + "]";
}

void add_stats(GraphStats& total, const GraphStats& s) {
  total.frames += s.frames;
  total.reconstructed_frames += s.reconstructed_frames;
  total.frames_with_reconstructed_edges += s.frames_with_reconstructed_edges;
  total.reconstructed_edges += s.reconstructed_edges;
  total.reconstructed_paths += s.reconstructed_paths;
  total.reconstructed_path_edges += s.reconstructed_path_edges;
  total.frames_reaching_min_path += s.frames_reaching_min_path;
}

/// Marks a Reconstructor busy for the length of a call; a second thread
/// entering meanwhile gets ReconstructionError (the instance is not
/// thread-safe, and silent corruption would be worse than an error).
class InUse {
 public:
  explicit InUse(std::atomic<bool>& flag) : flag_(flag) {
    bool expected = false;
    if (!flag_.compare_exchange_strong(expected, true, std::memory_order_acquire))
      throw ReconstructionError(
          "Reconstructor: called while another call on the same instance is running (from another "
          "thread, or from a run() callback); a Reconstructor is not thread-safe (use one per stream, "
          "or serialise the calls)");
  }
  ~InUse() { flag_.store(false, std::memory_order_release); }
  InUse(const InUse&) = delete;
  InUse& operator=(const InUse&) = delete;

 private:
  std::atomic<bool>& flag_;
};

using Clock = std::chrono::steady_clock;
double seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

}  // namespace

std::size_t MotionView::site_index(const std::string& name) const {
  for (std::size_t s = 0; s < sites.size(); ++s)
    if (sites[s].name == name) return s;
  throw InvalidArgument(path + ": no sensor site '" + name + "'");
}

std::vector<std::string> MotionView::site_names() const {
  std::vector<std::string> names;
  for (const SiteInfo& s : sites) names.push_back(s.name);
  return names;
}

std::vector<float> MotionView::features(const std::vector<std::string>& names) const {
  std::vector<std::size_t> index;
  for (const std::string& n : names) index.push_back(site_index(n));
  const std::size_t S = n_sites(), D = 3 * index.size();
  std::vector<float> out(n_frames * D);
  for (std::size_t r = 0; r < n_frames; ++r)
    for (std::size_t i = 0; i < index.size(); ++i)
      for (std::size_t c = 0; c < 3; ++c) out[r * D + 3 * i + c] = accelerations[(r * S + index[i]) * 3 + c];
  return out;
}

KinematicsView MotionView::kinematics() const noexcept {
  KinematicsView v;
  v.n_frames = n_frames;
  v.n_sites = n_sites();
  v.clip_index = clip_index;
  v.site_positions = site_positions;
  v.site_orientations = site_orientations;
  v.root_velocity = root_velocity;
  v.root_height = root_height;
  v.root_yaw_rate = root_yaw_rate;
  v.fps = static_cast<float>(fps);
  return v;
}

SkeletonKinematics MotionView::skeleton(const std::vector<std::string>& names) const {
  std::vector<SiteDefinition> defs;
  for (const std::string& name : names) {
    const SiteInfo& s = sites[site_index(name)];
    std::size_t joint = node_names.size();
    for (std::size_t j = 0; j < node_names.size(); ++j)
      if (node_names[j] == s.joint) joint = j;
    if (joint == node_names.size()) throw InvalidArgument(path + ": site '" + name + "' is on an unknown node '" + s.joint + "'");
    SiteDefinition d;
    d.joint = joint;
    d.offset = {s.offset[0], s.offset[1], s.offset[2]};
    d.mount = {s.mount[0], s.mount[1], s.mount[2], s.mount[3]};
    defs.push_back(d);
  }
  return SkeletonKinematics(node_parents, node_offsets, std::move(defs));
}

void MotionView::check() const {
  auto need = [&](const void* p, const char* name) {
    if (p == nullptr) throw InvalidArgument(path + ": motion data without " + name);
  };
  need(accelerations, "accelerations");
  need(free_accelerations, "free_accelerations");
  need(site_positions, "site_positions");
  need(site_orientations, "site_orientations");
  need(root_velocity, "root_velocity");
  need(root_height, "root_height");
  need(root_yaw_rate, "root_yaw_rate");
  need(rotations, "rotations");
  need(joint_positions, "joint_positions");
  need(clip_index, "clip_index");
  if (!(fps > 0.0) || !std::isfinite(fps)) throw InvalidArgument(path + ": fps must be > 0");
  if (n_frames == 0) throw InvalidArgument(path + ": no frames");
  if (node_names.empty() || node_parents.size() != node_names.size() || node_offsets.size() != 3 * node_names.size())
    throw InvalidArgument(path + ": skeleton names, parents and offsets disagree in length");
  if (sites.empty()) throw InvalidArgument(path + ": no sensor sites");
  for (int c = 0; c < 3; ++c)
    if (std::fabs(gravity[static_cast<std::size_t>(c)] - kGravity[c]) > 1e-9)
      throw ReconstructionError(path + ": the manifest's gravity (" + std::to_string(gravity[0]) + ", " +
                                std::to_string(gravity[1]) + ", " + std::to_string(gravity[2]) +
                                ") is not the (0, -9.81, 0) m/s^2 that the acceleration model and the pose "
                                "solver use (cpp/include/sparsemocap/gravity.hpp)");
}

MotionView motion_view(const Database& db) {
  MotionView v;
  v.path = db.path();
  v.fps = db.fps();
  v.n_frames = db.n_frames();
  v.node_names = db.node_names();
  v.node_parents.assign(db.node_parents().begin(), db.node_parents().end());
  for (const auto& o : db.node_offsets()) v.node_offsets.insert(v.node_offsets.end(), o.begin(), o.end());
  v.sites = db.sites();
  v.gravity = db.gravity();
  v.accelerations = db.accelerations();
  v.free_accelerations = db.free_accelerations();
  v.site_positions = db.site_positions();
  v.site_orientations = db.site_orientations();
  v.root_velocity = db.root_velocity();
  v.root_height = db.root_height();
  v.root_yaw_rate = db.root_yaw_rate();
  v.rotations = db.rotations();
  v.joint_positions = db.joint_positions();
  v.clip_index = db.clip_index();
  v.keep_alive = std::make_shared<const Database>(db);
  return v;
}

void ReconstructorConfig::validate() const {
  if (sensors.empty()) bad_field("sensors", "must name at least one sensor");
  for (std::size_t i = 0; i < sensors.size(); ++i) {
    if (sensors[i].empty()) bad_field("sensors", "sensor " + std::to_string(i) + " has an empty name");
    for (std::size_t j = 0; j < i; ++j)
      if (sensors[j] == sensors[i])
        bad_field("sensors", "must be distinct, '" + sensors[i] + "' is given twice in " + list_text(sensors));
  }
  if (!weights.empty() && weights.size() != sensors.size())
    bad_field("weights", "needs one weight per sensor (" + std::to_string(sensors.size()) + "), got " +
                             std::to_string(weights.size()));
  for (std::size_t i = 0; i < weights.size(); ++i)
    if (!std::isfinite(weights[i]) || weights[i] < 0.0)
      bad_field("weights", "weight of '" + sensors[i] + "' must be finite and >= 0, got " + std::to_string(weights[i]));
  if (k < 1) bad_field("k", "k must be >= 1, got 0");
  if (graph.window < 2) bad_field("graph.window", "must be >= 2, got " + std::to_string(graph.window));
  if (graph.min_path != 0 && (graph.min_path > graph.window || (graph.min_path < 3 && graph.window > 2)))
    bad_field("graph.min_path", "must be in [3, window=" + std::to_string(graph.window) + "] (0 = window), got " +
                                    std::to_string(graph.min_path));
  if (graph.max_step < 1) bad_field("graph.max_step", "must be >= 1, got 0");
  if (graph.n_paths < 1) bad_field("graph.n_paths", "must be >= 1, got 0");
  if (std::isnan(graph.threshold)) bad_field("graph.threshold", "must not be NaN");
  if (!std::isfinite(graph.reconstruction_cost_weight) || graph.reconstruction_cost_weight < 0.0f)
    bad_field("graph.reconstruction_cost_weight", "must be finite and >= 0");
  if (blend < 1 || blend > graph.n_paths)
    bad_field("blend", "blend must be in [1, n_paths=" + std::to_string(graph.n_paths) + "], got " +
                           std::to_string(blend));
  if (mode != PoseMode::kSelect && mode != PoseMode::kOptimise) bad_field("mode", "mode is not select or optimise");
  if (smoothing != Smoothing::kNone && smoothing != Smoothing::kCausal)
    bad_field("smoothing", "smoothing is not none or causal");
  if (!(smoothing_alpha > 0.0 && smoothing_alpha <= 1.0))
    bad_field("smoothing_alpha", "smoothing_alpha must be in (0, 1], got " + std::to_string(smoothing_alpha));
  if (smoothing_stages < 1) bad_field("smoothing_stages", "must be >= 1, got 0");
  if (!std::isfinite(smoothing_spread) || smoothing_spread < 0.0)
    bad_field("smoothing_spread", "must be finite and >= 0, got " + std::to_string(smoothing_spread));
  for (double a : feature_lowpass)
    if (!(a > 0.0 && a <= 1.0))
      bad_field("feature_lowpass", "every gain must be in (0, 1], got " + std::to_string(a));
  if (!std::isfinite(lowpass_weight) || lowpass_weight < 0.0)
    bad_field("lowpass_weight", "must be finite and >= 0, got " + std::to_string(lowpass_weight));
  if (!std::isfinite(orientation_weight) || !(orientation_weight > 0.0))
    bad_field("orientation_weight", "must be finite and > 0, got " + std::to_string(orientation_weight));
  if (orientation_window == 1) bad_field("orientation_window", "must be 0 (graph.window) or >= 2, got 1");
  if (orientation_window != 0 && graph.min_path > orientation_window)
    bad_field("orientation_window", "must be >= graph.min_path=" + std::to_string(graph.min_path) + ", got " +
                                        std::to_string(orientation_window));
  if (!std::isfinite(angular_velocity_weight) || !(angular_velocity_weight > 0.0))
    bad_field("angular_velocity_weight", "must be finite and > 0, got " + std::to_string(angular_velocity_weight));
  if (!(angular_velocity_lowpass > 0.0 && angular_velocity_lowpass <= 1.0))
    bad_field("angular_velocity_lowpass", "must be in (0, 1], got " + std::to_string(angular_velocity_lowpass));
  for (const std::string& h : orientation_heading)
    if (std::find(sensors.begin(), sensors.end(), h) == sensors.end())
      bad_field("orientation_heading", "'" + h + "' is not one of the sensors " + list_text(sensors));
  if (search_history == 0) bad_field("search_history", "must be >= 1, got 0");
  if (!std::isfinite(search_budget) || (search_budget != 0.0 && search_budget < 1.0))
    bad_field("search_budget", "must be 0 (exact search) or finite and >= 1, got " + std::to_string(search_budget));
  if (blend_weighting != BlendWeighting::kKernel && blend_weighting != BlendWeighting::kInverse)
    bad_field("blend_weighting", "is not kernel or inverse");
  if (!std::isfinite(local_regression) || local_regression < 0.0)
    bad_field("local_regression", "must be finite and >= 0 (0 = off), got " + std::to_string(local_regression));
  if (!std::isfinite(orientation_local_regression) || orientation_local_regression < 0.0)
    bad_field("orientation_local_regression",
              "must be finite and >= 0 (0 = off), got " + std::to_string(orientation_local_regression));
  if (local_regression_paths < 2)
    bad_field("local_regression_paths", "must be >= 2, got " + std::to_string(local_regression_paths));
  if (local_regression_lags < 1)
    bad_field("local_regression_lags", "must be >= 1, got " + std::to_string(local_regression_lags));
  if (!(local_regression_smoothing > 0.0 && local_regression_smoothing <= 1.0))
    bad_field("local_regression_smoothing",
              "must be in (0, 1] (1 = none), got " + std::to_string(local_regression_smoothing));
  if (!std::isfinite(local_regression_max_distance) || local_regression_max_distance < 0.0)
    bad_field("local_regression_max_distance",
              "must be finite and >= 0 (0 = no limit), got " + std::to_string(local_regression_max_distance));
  if (!std::isfinite(local_regression_sigma) || local_regression_sigma < 0.0)
    bad_field("local_regression_sigma",
              "must be finite and >= 0 (0 = blend_sigma), got " + std::to_string(local_regression_sigma));
  if (!std::isfinite(blend_sigma) || !(blend_sigma > 0.0))
    bad_field("blend_sigma", "must be finite and > 0, got " + std::to_string(blend_sigma));
  try {
    solver.validate();
  } catch (const InvalidArgument& e) {
    bad_field("solver", e.what());
  }
}

ReconstructorConfig ReconstructorConfig::effective() const {
  ReconstructorConfig c = *this;
  if (c.mode == PoseMode::kOptimise) {
    c.graph.n_paths = std::max(c.graph.n_paths, kOptimiseCandidates);
    c.blend = std::max(c.blend, kOptimiseCandidates);
  }
  if (c.weights.empty())
    for (const std::string& s : c.sensors) c.weights.push_back(default_sensor_weight(s));
  return c;
}

ReconstructorConfig ReconstructorConfig::for_sensors(std::vector<std::string> sensors) {
  ReconstructorConfig c;
  const SensorCountDefaults d = sensor_count_defaults(sensors.size());
  c.sensors = std::move(sensors);
  c.smoothing_alpha = d.alpha;
  c.smoothing_stages = d.stages;
  c.smoothing_spread = d.spread;
  c.blend_sigma = d.blend_sigma;
  return c;
}

/// The tree, graph and (mode optimise) solver of one sensor subset.
struct Search {
  std::vector<std::size_t> sites;  // database site of each used sensor
  KdTree tree;
  NeighbourhoodGraph graph;
  std::unique_ptr<PoseSolver> solver;
  // search_budget: the work of this subset's last search_history searches
  // (a ring), primed with the work of as many database rows searched as
  // queries, so that a stream's first frames have a budget too
  std::vector<std::size_t> prior, work, work_sorted;
  std::size_t work_next = 0;
  // local_regression only: the rows' search features (as the tree got them),
  // the scale of each column in the tree's distance (sqrt of its block's
  // weight), and the skeleton for the corrected pose's positions
  double ridge = 0.0;  // the correction's ridge (0 = off)
  std::size_t fit_first = 0;  // first search-feature column of the fit; rows hold column_scale.size() from it
  std::vector<float> rows;
  std::vector<double> column_scale;
  std::unique_ptr<SkeletonKinematics> skeleton;
  // local_regression_lags / _smoothing of this search: a stream with
  // orientations keeps 1 and 1 (the newest node, no low-pass): the lags and
  // the low-pass cost it 0.35 cm (docs/accuracy.md (s))
  std::size_t lags = 1;
  double smoothing = 1.0;

  /// The work budget of the next search: `factor` times the median of the
  /// ring; 0 (none) when factor is 0.
  std::size_t budget(double factor) {
    if (factor == 0.0 || work.empty()) return 0;
    work_sorted = work;
    const auto mid = work_sorted.begin() + static_cast<std::ptrdiff_t>(work_sorted.size() / 2);
    std::nth_element(work_sorted.begin(), mid, work_sorted.end());
    return std::max<std::size_t>(1, static_cast<std::size_t>(factor * static_cast<double>(*mid)));
  }
  void record(std::size_t units) {
    if (work.empty()) return;
    work[work_next] = units;
    work_next = (work_next + 1) % work.size();
  }
  void forget_work() {
    work = prior;
    work_next = 0;
  }
  /// The prior: the work of `history` evenly spaced rows of `features`
  /// [n, width], each searched for its k nearest.
  void prime(const std::vector<float>& features, std::size_t n, std::size_t width, std::size_t k,
             std::size_t history) {
    const std::size_t m = std::min(history, n);
    std::vector<Hit> hits;
    prior.clear();
    for (std::size_t i = 0; i < m; ++i) {
      const std::size_t row = (2 * i + 1) * n / (2 * m);
      prior.push_back(tree.query_bounded(features.data() + row * width, k, hits, 0).units);
    }
    forget_work();
  }
};

struct Reconstructor::Impl {
  using FrameCallback = Reconstructor::FrameCallback;
  struct SensorState {
    double last[3] = {0.0, 0.0, 0.0};
    bool has_last = false;
    std::size_t missing = 0;
    bool dropped = false;
    LowpassState lowpass;
    double orientation[4] = {0.0, 0.0, 0.0, 1.0};  // the last good one (with orientations)
    double angular_velocity[3] = {0.0, 0.0, 0.0};  // the last good one (with angular velocities)
    LowpassState angular_lowpass;                  // its low-pass (one gain)
  };
  struct Filter {
    bool enabled = false;
    bool has_state = false;
    std::vector<double> state;  // [stages * J * 4]
  };

  MotionView db;
  ReconstructorConfig cfg;  // effective
  std::size_t n_nodes = 0, n_db_sites = 0;
  std::vector<std::size_t> site_of;  // per sensor: database site index
  std::size_t root_site = 0;
  kin::Quat mount_inv{};
  double dt = 0.0;

  // per (sensor subset, with orientation features, with angular-velocity
  // features): built on first use
  using SearchKey = std::tuple<std::vector<std::size_t>, bool, bool>;
  std::map<SearchKey, std::unique_ptr<Search>> searches;
  mutable std::mutex searches_mutex;  // the map only: prepare() inserts from another thread
  std::vector<bool> heading_sensor;  // per sensor: one of the orientation features' heading
  int with_orientation = -1;         // of the stream since reset: -1 unknown, 0 no, 1 yes
  int with_angular = -1;             // the same for angular velocities
  std::vector<double> angular_gain;  // {angular_velocity_lowpass}
  std::vector<SensorState> state;
  std::vector<std::size_t> active;
  Filter filter;
  double yaw = 0.0;
  bool has_root = false;
  kin::Vec3 root{};
  FramePose pose;
  bool has_pose = false;
  GraphStats graph_totals;  // of the subsets left since reset
  std::uint64_t frames = 0;
  double t_search = 0.0, t_graph = 0.0, t_pose = 0.0;
  std::uint64_t search_work = 0, searches_cut = 0;
  mutable std::atomic<bool> busy{false};

  // per-frame scratch (reused: no allocation after warm-up)
  std::vector<Hit> hits;
  std::vector<float> query;
  std::vector<std::size_t> delivering;  // scratch of update_gaps: reused, no per-frame allocation
  std::vector<double> measured, weights, candidates, site_acc, local, quats, spread_mean;
  std::vector<double> lr_x, lr_y, lr_u, lr_at, lr_delta;  // local_regression
  // local_regression_lags: the fitted query columns of the last lags - 1
  // frames (a ring, newest at lr_hist_next - 1); local_regression_smoothing:
  // the low-passed correction
  std::vector<float> lr_hist;
  std::size_t lr_hist_n = 0, lr_hist_next = 0;
  std::vector<double> lr_state;
  bool lr_has_state = false;
  LocalRegressionScratch lr_scratch;
  std::vector<std::size_t> heading;
  std::vector<SensorDrop> drops;
  PoseKinematics fk;

  Impl(MotionView data, const ReconstructorConfig& config) : db(std::move(data)) {
    config.validate();
    db.check();
    cfg = config.effective();
    n_nodes = db.n_nodes();
    n_db_sites = db.n_sites();
    if (cfg.k > db.n_frames)
      bad_field("k", "k must be in [1, " + std::to_string(db.n_frames) + "] (database frames), got " +
                         std::to_string(cfg.k));
    for (const std::string& s : cfg.sensors) {
      std::size_t index = 0;
      try {
        index = db.site_index(s);
      } catch (const InvalidArgument&) {
        bad_field("sensors", "the database " + db.path + " has no sensor site '" + s + "' (it has " +
                                 list_text(db.site_names()) + ")");
      }
      site_of.push_back(index);
    }
    find_root_site();
    find_heading_sensors();
    angular_gain = {cfg.angular_velocity_lowpass};
    dt = 1.0 / db.fps;
    reset();
  }

  /// The site on the root node without offset: its stored orientation times
  /// the inverse mount is the root's own rotation in the heading frame.
  void find_root_site() {
    const std::string& root_name = db.node_names.at(0);
    for (std::size_t s = 0; s < db.sites.size(); ++s) {
      const SiteInfo& site = db.sites[s];
      if (site.joint == root_name && site.offset[0] == 0.0 && site.offset[1] == 0.0 && site.offset[2] == 0.0) {
        root_site = s;
        const kin::Quat m = kin::normalised({site.mount[0], site.mount[1], site.mount[2], site.mount[3]});
        mount_inv = kin::conjugate(m);
        return;
      }
    }
    throw ReconstructionError(db.path + ": no sensor site on the root node '" + root_name +
                              "'; cannot express the root rotation in the heading frame");
  }

  /// The orientation features' heading sensors: orientation_heading, else
  /// the sensors on the root node (a pelvis sensor), else lankle and rankle;
  /// none flagged means every active sensor (heading_of()).
  void find_heading_sensors() {
    const std::size_t n = cfg.sensors.size();
    heading_sensor.assign(n, false);
    auto flag = [&](auto&& pick) {
      bool any = false;
      for (std::size_t s = 0; s < n; ++s)
        if (pick(s)) heading_sensor[s] = any = true;
      return any;
    };
    if (!cfg.orientation_heading.empty()) {
      flag([&](std::size_t s) {
        return std::find(cfg.orientation_heading.begin(), cfg.orientation_heading.end(), cfg.sensors[s]) !=
               cfg.orientation_heading.end();
      });
      return;
    }
    if (flag([&](std::size_t s) { return db.sites[site_of[s]].joint == db.node_names.at(0); })) return;
    flag([&](std::size_t s) { return cfg.sensors[s] == "lankle" || cfg.sensors[s] == "rankle"; });
  }

  /// Heading sensors of a subset (positions in it); every one when none is flagged.
  void heading_of(const std::vector<std::size_t>& sensors, std::vector<std::size_t>& out) const {
    out.clear();
    for (std::size_t i = 0; i < sensors.size(); ++i)
      if (heading_sensor[sensors[i]]) out.push_back(i);
    if (out.empty())
      for (std::size_t i = 0; i < sensors.size(); ++i) out.push_back(i);
  }

  Search* find_search(const SearchKey& key) const {
    const std::lock_guard<std::mutex> lock(searches_mutex);
    auto found = searches.find(key);
    return found == searches.end() ? nullptr : found->second.get();
  }

  SearchKey stream_key(const std::vector<std::size_t>& sensors) const {
    return SearchKey(sensors, with_orientation == 1, with_angular == 1);
  }

  Search* current_search() const { return find_search(stream_key(active)); }

  /// The search of a sensor subset, built on first use (or taken from prepare()).
  Search& search(const std::vector<std::size_t>& sensors) {
    const SearchKey key = stream_key(sensors);
    if (Search* found = find_search(key)) return *found;
    return insert_search(key, build_search(sensors, std::get<1>(key), std::get<2>(key)));
  }

  /// Keeps the first search built for a key (prepare() may race push()).
  Search& insert_search(const SearchKey& key, std::unique_ptr<Search> made) {
    const std::lock_guard<std::mutex> lock(searches_mutex);
    return *searches.emplace(key, std::move(made)).first->second;
  }

  /// Build the subset's features, tree, graph and solver. Reads only what
  /// is fixed at construction (the data, the config, the sites), so
  /// prepare() may run it on another thread while the stream is pushed.
  std::unique_ptr<Search> build_search(const std::vector<std::size_t>& sensors, bool oriented, bool angular) const {
    std::vector<std::string> names;
    std::vector<std::size_t> sites;
    std::vector<float> wf;
    std::vector<double> wd;
    for (std::size_t s : sensors) {
      names.push_back(cfg.sensors[s]);
      sites.push_back(site_of[s]);
      wf.push_back(static_cast<float>(cfg.weights[s]));
      wd.push_back(cfg.weights[s]);
    }
    const std::vector<float> raw = db.features(names);
    const std::size_t G = cfg.feature_lowpass.size(), D = 3 * names.size();
    std::vector<float> tree_w = wf;  // one weight per 3-column block
    for (std::size_t g = 0; g < G; ++g)
      for (float w : wf) tree_w.push_back(w * static_cast<float>(cfg.lowpass_weight));
    std::vector<float> features =
        G == 0 ? raw : lowpass_features(raw.data(), db.n_frames, D, db.clip_index, cfg.feature_lowpass);
    std::size_t width = D * (1 + G);
    if (oriented) append_orientation_features(sensors, sites, features, tree_w, width);
    if (angular) append_angular_velocity_features(sites, features, tree_w, width);
    KdTree tree(features.data(), db.n_frames, width, tree_w);
    GraphConfig graph_config = cfg.graph;
    if (oriented && cfg.orientation_window != 0) graph_config.window = cfg.orientation_window;
    const double ridge = cfg.mode != PoseMode::kSelect ? 0.0
                         : oriented                     ? cfg.orientation_local_regression
                                                        : cfg.local_regression;
    // the correction's fit runs over more paths than the blend (the blend's are its first)
    if (ridge > 0.0) graph_config.n_paths = std::max(graph_config.n_paths, cfg.local_regression_paths);
    NeighbourhoodGraph graph(db.kinematics(), sites, wf, graph_config);
    std::unique_ptr<PoseSolver> solver;
    if (cfg.mode == PoseMode::kOptimise) {
      std::vector<std::size_t> used(names.size());
      for (std::size_t i = 0; i < used.size(); ++i) used[i] = i;
      solver = std::make_unique<PoseSolver>(db.skeleton(names), std::move(used), std::move(wd), db.fps,
                                            cfg.solver);
    }
    auto made = std::unique_ptr<Search>(
        new Search{std::move(sites), std::move(tree), std::move(graph), std::move(solver), {}, {}, {}, 0, 0.0, 0, {}, {}, nullptr});
    if (cfg.search_budget != 0.0) made->prime(features, db.n_frames, width, cfg.k, cfg.search_history);
    if (ridge > 0.0) {
      // local_regression_orientation_block: the fit on the orientations only
      // (a sensor's rotation is close to linear in its chain's local
      // rotations over the candidates' spread, its specific force is not).
      // local_regression_readings_block: without orientations, the newest readings only
      const bool block = oriented && cfg.local_regression_orientation_block;
      const bool readings = !oriented && cfg.local_regression_readings_block;
      const std::size_t first = block ? D * (1 + G) : 0;
      const std::size_t count = block ? kOrientationFeatures * names.size() : readings ? D : width;
      made->ridge = ridge;
      for (std::size_t c = first; c < first + count; ++c)
        made->column_scale.push_back(std::sqrt(static_cast<double>(tree_w[c / 3])));
      made->fit_first = first;
      made->rows.resize(db.n_frames * count);
      for (std::size_t r = 0; r < db.n_frames; ++r)
        std::copy(features.begin() + static_cast<std::ptrdiff_t>(r * width + first),
                  features.begin() + static_cast<std::ptrdiff_t>(r * width + first + count),
                  made->rows.begin() + static_cast<std::ptrdiff_t>(r * count));
      made->skeleton = std::make_unique<SkeletonKinematics>(db.skeleton(names));
      if (!oriented) {
        made->lags = cfg.local_regression_lags;
        made->smoothing = cfg.local_regression_smoothing;
      }
    }
    return made;
  }

  void prepare(const std::vector<std::size_t>& sensors, bool oriented, bool angular) {
    for (std::size_t i = 0; i < sensors.size(); ++i) {
      if (sensors[i] >= cfg.sensors.size())
        throw ReconstructionError("Reconstructor.prepare: sensor index " + std::to_string(sensors[i]) +
                                  " is out of range (" + std::to_string(cfg.sensors.size()) + " sensors)");
      if (i > 0 && sensors[i] <= sensors[i - 1])
        throw ReconstructionError("Reconstructor.prepare: sensor indices must be ascending and distinct");
    }
    if (sensors.empty()) throw ReconstructionError("Reconstructor.prepare: no sensor given");
    const SearchKey key(sensors, oriented, angular);
    if (find_search(key) == nullptr) insert_search(key, build_search(sensors, oriented, angular));
  }

  /// Database rows [N, width] -> [N, width + 9 |sensors|] with the stored
  /// site orientations' features; their tree weight orientation_weight^2.
  void append_orientation_features(const std::vector<std::size_t>& sensors, const std::vector<std::size_t>& sites,
                                   std::vector<float>& features, std::vector<float>& tree_w,
                                   std::size_t& width) const {
    std::vector<std::size_t> ref;
    heading_of(sensors, ref);
    const std::vector<float> ori = orientation_feature_rows(db.site_orientations, db.n_frames, n_db_sites, sites, ref);
    append_block(ori, kOrientationFeatures * sites.size(), cfg.orientation_weight, features, tree_w, width);
  }

  /// The same with the sites' angular velocities (angular_velocity_rows(),
  /// low-passed per clip); their tree weight angular_velocity_weight^2.
  void append_angular_velocity_features(const std::vector<std::size_t>& sites, std::vector<float>& features,
                                        std::vector<float>& tree_w, std::size_t& width) const {
    std::vector<float> rates = angular_velocity_rows(db.site_orientations, db.root_yaw_rate, db.clip_index,
                                                     db.n_frames, n_db_sites, sites, db.fps);
    const std::size_t V = kAngularVelocityFeatures * sites.size();
    lowpass_rows(rates.data(), db.n_frames, V, db.clip_index, cfg.angular_velocity_lowpass);
    append_block(rates, V, cfg.angular_velocity_weight, features, tree_w, width);
  }

  /// Rows [N, width] -> [N, width + B] with `block` [N, B] after them, its
  /// tree weight scale^2 (a feature scale, squared in the distance).
  void append_block(const std::vector<float>& block, std::size_t B, double scale, std::vector<float>& features,
                    std::vector<float>& tree_w, std::size_t& width) const {
    const std::size_t W = width + B;
    std::vector<float> joined(db.n_frames * W);
    for (std::size_t r = 0; r < db.n_frames; ++r) {
      std::copy(features.begin() + static_cast<std::ptrdiff_t>(r * width),
                features.begin() + static_cast<std::ptrdiff_t>((r + 1) * width),
                joined.begin() + static_cast<std::ptrdiff_t>(r * W));
      std::copy(block.begin() + static_cast<std::ptrdiff_t>(r * B), block.begin() + static_cast<std::ptrdiff_t>((r + 1) * B),
                joined.begin() + static_cast<std::ptrdiff_t>(r * W + width));
    }
    features = std::move(joined);
    tree_w.insert(tree_w.end(), B / 3, static_cast<float>(scale * scale));  // one weight per 3-column block
    width = W;
  }

  void reset() {
    const std::lock_guard<std::mutex> lock(searches_mutex);
    for (auto& entry : searches) {
      entry.second->graph.reset();
      if (entry.second->solver) entry.second->solver->reset();
      entry.second->forget_work();  // a stream's budget depends on that stream only
    }
    with_orientation = with_angular = -1;
    lr_hist_n = lr_hist_next = 0;
    lr_has_state = false;
    state.assign(cfg.sensors.size(), SensorState{});
    for (SensorState& st : state) {
      st.lowpass = LowpassState(cfg.feature_lowpass.size());
      st.angular_lowpass = LowpassState(1);
    }
    active.clear();
    for (std::size_t s = 0; s < cfg.sensors.size(); ++s) active.push_back(s);
    filter = Filter{cfg.smoothing == Smoothing::kCausal, false, {}};
    yaw = 0.0;
    has_root = false;
    root = {};
    has_pose = false;
    pose = FramePose{};
    graph_totals = GraphStats{};
    frames = 0;
    t_search = t_graph = t_pose = 0.0;
    search_work = searches_cut = 0;
  }

  /// Start a fresh window on another subset (paths do not carry over).
  void switch_to(const std::vector<std::size_t>& next) {
    if (const Search* current = current_search()) add_stats(graph_totals, current->graph.stats());
    Search& s = search(next);
    s.graph.reset();
    if (s.solver) s.solver->reset();
    active = next;
    lr_hist_n = lr_hist_next = 0;  // the fit's columns and paths start again with the graph
    lr_has_state = false;
  }

  ReconstructorStats stats() const {
    ReconstructorStats out;
    out.graph = graph_totals;
    if (const Search* current = current_search()) add_stats(out.graph, current->graph.stats());
    out.frames = frames;
    out.search_seconds = t_search;
    out.graph_seconds = t_graph;
    out.pose_seconds = t_pose;
    out.search_work = search_work;
    out.searches_cut = searches_cut;
    return out;
  }

  /// A usable quaternion: finite and not zero.
  static bool valid_quat(const double* q) {
    for (int c = 0; c < 4; ++c)
      if (!std::isfinite(q[c])) return false;
    return q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] > 1e-12;
  }

  /// Hold short gaps, drop sensors missing for more than max_gap frames.
  /// Fills `delivering` with the sensors that take part in this frame.
  static bool finite3(const double* v) { return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]); }

  template <typename T>
  const std::vector<std::size_t>& update_gaps(const T* readings, const double* orientations,
                                              const double* angular_velocities) {
    drops.clear();
    std::vector<std::size_t>& now = delivering;
    now.clear();
    for (std::size_t s = 0; s < state.size(); ++s) {
      SensorState& st = state[s];
      const T* row = readings + 3 * s;
      const double* q = orientations == nullptr ? nullptr : orientations + 4 * s;
      const double* w = angular_velocities == nullptr ? nullptr : angular_velocities + 3 * s;
      if (std::isfinite(row[0]) && std::isfinite(row[1]) && std::isfinite(row[2]) && (q == nullptr || valid_quat(q)) &&
          (w == nullptr || finite3(w))) {
        for (int c = 0; c < 3; ++c) st.last[c] = static_cast<double>(row[c]);
        if (q != nullptr) std::copy(q, q + 4, st.orientation);
        if (w != nullptr) std::copy(w, w + 3, st.angular_velocity);
        st.has_last = true;
        st.missing = 0;
        st.dropped = false;
        st.lowpass.update(st.last, cfg.feature_lowpass);
        if (w != nullptr) st.angular_lowpass.update(st.angular_velocity, angular_gain);
      } else {
        ++st.missing;
        if (st.has_last) {  // the held sample, as searched
          st.lowpass.update(st.last, cfg.feature_lowpass);
          if (w != nullptr) st.angular_lowpass.update(st.angular_velocity, angular_gain);
        }
        if (!st.has_last || (st.missing > cfg.max_gap && !st.dropped)) {
          if (!st.dropped && st.has_last) drops.push_back({s, st.missing});
          st.dropped = true;
        }
      }
      if (st.has_last && !st.dropped) now.push_back(s);
    }
    return now;
  }

  /// Fixes whether the stream has an optional input (at its first push).
  static void set_input_mode(int& mode_of_stream, bool given, const char* what) {
    const int mode = given ? 1 : 0;
    if (mode_of_stream == -1) {
      mode_of_stream = mode;
      return;
    }
    if (mode_of_stream != mode)
      throw ReconstructionError(std::string("Reconstructor.push: the stream started ") +
                                (given ? "without " : "with ") + what + "; got a frame " + (given ? "with" : "without") +
                                " them (reset() to start another stream)");
  }

  template <typename T>
  const FramePose& push(const T* readings, const double* orientations = nullptr,
                        const double* angular_velocities = nullptr) {
    set_input_mode(with_orientation, orientations != nullptr, "orientations");
    set_input_mode(with_angular, angular_velocities != nullptr, "angular velocities");
    const std::vector<std::size_t>& now = update_gaps(readings, orientations, angular_velocities);
    if (now.empty()) {
      if (!has_pose) throw SensorError("no sensor has delivered a valid sample yet");
      pose.dropped = drops;
      pose.held = true;
      return pose;
    }
    if (now != active) switch_to(now);
    Search& s = search(active);
    const std::size_t A = active.size(), G = cfg.feature_lowpass.size();
    query.resize(3 * A * (1 + G));
    for (std::size_t i = 0; i < A; ++i) {
      const SensorState& st = state[active[i]];
      for (std::size_t c = 0; c < 3; ++c) query[3 * i + c] = static_cast<float>(st.last[c]);
      for (std::size_t g = 0; g < G; ++g)
        for (std::size_t c = 0; c < 3; ++c)
          query[3 * A * (1 + g) + 3 * i + c] = static_cast<float>(st.lowpass.value(g)[c]);
    }
    if (with_orientation == 1) {
      quats.resize(4 * A);
      for (std::size_t i = 0; i < A; ++i) {
        const double* q = state[active[i]].orientation;
        std::copy(q, q + 4, quats.begin() + static_cast<std::ptrdiff_t>(4 * i));
      }
      heading_of(active, heading);
      const std::size_t base = query.size();
      query.resize(base + kOrientationFeatures * A);
      orientation_features(quats.data(), A, heading, query.data() + base);
    }
    if (with_angular == 1) {
      const std::size_t base = query.size();
      query.resize(base + kAngularVelocityFeatures * A);
      for (std::size_t i = 0; i < A; ++i)
        for (std::size_t c = 0; c < 3; ++c)
          query[base + 3 * i + c] = static_cast<float>(state[active[i]].angular_lowpass.value(0)[c]);
    }

    const auto t0 = Clock::now();
    const SearchWork work = s.tree.query_bounded(query.data(), cfg.k, hits, s.budget(cfg.search_budget));
    const auto t1 = Clock::now();
    s.record(work.units);
    search_work += work.units;
    searches_cut += work.complete ? 0 : 1;
    const FrameResult& result = s.graph.push(hits.data(), hits.size(), query.data());
    const auto t2 = Clock::now();
    synthesise(result, s);
    if (s.skeleton && s.lags > 1) remember_query(s);
    const auto t3 = Clock::now();
    ++frames;
    t_search += seconds(t0, t1);
    t_graph += seconds(t1, t2);
    t_pose += seconds(t2, t3);
    pose.dropped = drops;
    pose.held = false;
    has_pose = true;
    return pose;
  }

  void synthesise(const FrameResult& result, Search& s) {
    if (result.paths.empty()) throw ReconstructionError("the neighbourhood graph returned no path");
    const std::size_t n_paths = std::min(cfg.blend, result.paths.size());
    const std::size_t J = n_nodes, S = n_db_sites;
    pose.database_frames.resize(n_paths);
    weights.resize(n_paths);
    double sum = 0.0, c_min = result.paths[0].cost;
    for (std::size_t p = 0; p < n_paths; ++p) c_min = std::min(c_min, result.paths[p].cost);
    for (std::size_t p = 0; p < n_paths; ++p) {
      pose.database_frames[p] = result.path_nodes(p)[result.paths[p].length - 1];
      const double c = result.paths[p].cost;
      if (cfg.blend_weighting == BlendWeighting::kKernel) {
        const double z = (c - c_min) / cfg.blend_sigma;
        weights[p] = std::exp(-z * z);
      } else {
        weights[p] = 1.0 / (c + 1e-6);
      }
      sum += weights[p];
    }
    for (double& w : weights) w /= sum;

    // Candidate poses, the root's rotation in the heading frame.
    const float* rotations = db.rotations;
    const float* site_orientations = db.site_orientations;
    candidates.resize(n_paths * J * 4);
    kin::Vec3 velocity{};
    double yaw_rate = 0.0, height = 0.0;
    for (std::size_t p = 0; p < n_paths; ++p) {
      const auto f = static_cast<std::size_t>(pose.database_frames[p]);
      const float* q = rotations + f * J * 4;
      double* out = candidates.data() + p * J * 4;
      for (std::size_t i = 0; i < J * 4; ++i) out[i] = static_cast<double>(q[i]);
      geometry::store_quat(geometry::load_quat(site_orientations + (f * S + root_site) * 4) * mount_inv, out);
      const float* v = db.root_velocity + 3 * f;
      velocity = velocity + weights[p] * kin::Vec3{v[0], v[1], v[2]};
      yaw_rate += weights[p] * static_cast<double>(db.root_yaw_rate[f]);
      height += weights[p] * static_cast<double>(db.root_height[f]);
    }

    local.resize(J * 4);
    pose.joint_positions.assign(J * 3, 0.0);
    if (!s.solver) {
      blend(n_paths);
      if (s.skeleton && n_paths > 1) {
        correct_blend(result, n_paths, s);
      } else {
        weighted_positions(n_paths, pose.joint_positions);
      }
    } else {
      optimise(n_paths, s, velocity, yaw_rate, height);
    }

    if (filter.enabled) {
      // smoothing_stages exponential filters in series, each fed the previous one's output
      const std::size_t n = J * 4, stages = cfg.smoothing_stages;
      if (!filter.has_state) {
        filter.state.resize(stages * n);
        geometry::normalise_quats(local.data(), J);
        for (std::size_t k = 0; k < stages; ++k)
          std::copy(local.begin(), local.end(), filter.state.begin() + static_cast<std::ptrdiff_t>(k * n));
        filter.has_state = true;
      } else {
        const double* input = local.data();
        // select: the pose's positions are the blended paths' weighted mean
        // already, unless the local correction replaced them by its FK
        const double alpha = smoothing_gain(n_paths, s.solver || s.skeleton ? nullptr : &pose.joint_positions);
        for (std::size_t k = 0; k < stages; ++k) {
          geometry::exponential_step(filter.state.data() + k * n, input, J, alpha);
          input = filter.state.data() + k * n;
        }
      }
      std::copy(filter.state.end() - static_cast<std::ptrdiff_t>(n), filter.state.end(), local.begin());
    }
    integrate_root(velocity, yaw_rate, height);
    pose.n_nodes = J;
    pose.rotations = local;
    const GraphPath& best = result.paths[0];
    pose.cost = best.cost;
    pose.path_length = best.length;
    pose.reconstructed = best.n_reconstructed > 0;
    pose.sensors = active;
  }

  /// The weighted mean of the blended paths' database joint positions, into `out` ([J*3], zeroed).
  void weighted_positions(std::size_t n_paths, std::vector<double>& out) const {
    const std::size_t n = n_nodes * 3;
    for (std::size_t p = 0; p < n_paths; ++p) {
      const float* src = db.joint_positions + static_cast<std::size_t>(pose.database_frames[p]) * n;
      for (std::size_t i = 0; i < n; ++i) out[i] += weights[p] * static_cast<double>(src[i]);
    }
  }

  /// The filter's gain this frame: smoothing_alpha, lowered by the blended
  /// paths' spread about their mean positions (`mean`, or computed when
  /// null) when smoothing_spread is set (see the config).
  double smoothing_gain(std::size_t n_paths, const std::vector<double>* mean) {
    if (cfg.smoothing_spread == 0.0) return cfg.smoothing_alpha;
    const std::size_t n = n_nodes * 3;
    if (mean == nullptr) {
      spread_mean.assign(n, 0.0);
      weighted_positions(n_paths, spread_mean);
      mean = &spread_mean;
    }
    double d2 = 0.0;
    for (std::size_t p = 0; p < n_paths; ++p) {
      const float* src = db.joint_positions + static_cast<std::size_t>(pose.database_frames[p]) * n;
      double sq = 0.0;
      for (std::size_t i = 0; i < n; ++i) {
        const double e = static_cast<double>(src[i]) - (*mean)[i];
        sq += e * e;
      }
      d2 += weights[p] * sq / static_cast<double>(n_nodes);
    }
    const double s2 = cfg.smoothing_spread * cfg.smoothing_spread;
    return cfg.smoothing_alpha * s2 / (s2 + d2);
  }

  /// Per joint: the sign-aligned (to the best path) weighted sum, normalised.
  void blend(std::size_t n_paths) {
    const std::size_t J = n_nodes;
    if (n_paths == 1) {
      std::copy(candidates.begin(), candidates.begin() + static_cast<std::ptrdiff_t>(J * 4), local.begin());
      return;
    }
    for (std::size_t j = 0; j < J; ++j) {
      const double* ref = candidates.data() + 4 * j;
      double m[4] = {0.0, 0.0, 0.0, 0.0};
      for (std::size_t p = 0; p < n_paths; ++p) {
        const double* q = candidates.data() + (p * J + j) * 4;
        const double d = q[0] * ref[0] + q[1] * ref[1] + q[2] * ref[2] + q[3] * ref[3];
        const double w = d < 0.0 ? -weights[p] : weights[p];
        for (int c = 0; c < 4; ++c) m[c] += w * q[c];
      }
      const double norm = std::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2] + m[3] * m[3]);
      for (int c = 0; c < 4; ++c) local[4 * j + static_cast<std::size_t>(c)] = m[c] / norm;
    }
  }

  /// local_regression_lags: keep this frame's fitted query columns (the last
  /// lags - 1 frames' are kept).
  void remember_query(const Search& s) {
    const std::size_t D = s.column_scale.size(), H = s.lags - 1;
    lr_hist.resize(H * D);
    std::copy(query.begin() + static_cast<std::ptrdiff_t>(s.fit_first),
              query.begin() + static_cast<std::ptrdiff_t>(s.fit_first + D),
              lr_hist.begin() + static_cast<std::ptrdiff_t>(lr_hist_next * D));
    lr_hist_next = (lr_hist_next + 1) % H;
    lr_hist_n = std::min(lr_hist_n + 1, H);
  }

  /// local_regression: turn the blend (`local`) by the local linear fit's
  /// correction (local_regression.hpp) over the blended paths' newest rows;
  /// positions by forward kinematics.
  void correct_blend(const FrameResult& result, std::size_t n_paths, const Search& s) {
    const std::size_t J = n_nodes, D = s.column_scale.size(), M = 3 * J, S = n_db_sites;
    const std::size_t P = std::max(n_paths, std::min(result.paths.size(), cfg.local_regression_paths));
    const double sigma = cfg.local_regression_sigma > 0.0 ? cfg.local_regression_sigma : cfg.blend_sigma;
    double c_min = result.paths[0].cost;
    for (std::size_t p = 0; p < P; ++p) c_min = std::min(c_min, result.paths[p].cost);
    lr_x.resize(P * D);
    lr_y.resize(P * M);
    lr_u.resize(P);
    lr_at.assign(D, 0.0);
    const float* query_cols = query.data() + s.fit_first;
    const std::size_t L = s.lags, H = L - 1;
    for (std::size_t p = 0; p < P; ++p) {
      const double z = (result.paths[p].cost - c_min) / sigma;
      lr_u[p] = std::exp(-z * z);
      const std::size_t len = result.paths[p].length;
      const auto* nodes = result.path_nodes(p);
      const auto f = static_cast<std::size_t>(nodes[len - 1]);
      const float* row = s.rows.data() + f * D;
      for (std::size_t c = 0; c < D; ++c)
        lr_x[p * D + c] = static_cast<double>(row[c]) - static_cast<double>(query_cols[c]);
      if (L > 1) {
        // local_regression_lags: node l back against the query l frames back
        // (a path shorter than that: its oldest node and time), averaged
        for (std::size_t l = 1; l < L; ++l) {
          const std::size_t back = std::min({l, len - 1, lr_hist_n});
          const float* old = s.rows.data() + static_cast<std::size_t>(nodes[len - 1 - back]) * D;
          const float* q = back == 0 ? query_cols : lr_hist.data() + ((lr_hist_next + H - back) % H) * D;
          for (std::size_t c = 0; c < D; ++c)
            lr_x[p * D + c] += static_cast<double>(old[c]) - static_cast<double>(q[c]);
        }
        for (std::size_t c = 0; c < D; ++c) lr_x[p * D + c] /= static_cast<double>(L);
      }
      for (std::size_t c = 0; c < D; ++c) {
        const double x = lr_x[p * D + c] * s.column_scale[c];
        lr_x[p * D + c] = x;
        if (p < n_paths) lr_at[c] += weights[p] * x;  // the blend's own mean feature
      }
      // the candidate's rotations (the blended ones are loaded already), the
      // root's as in synthesise(): its site orientation times the inverse mount
      const float* dbq = db.rotations + f * J * 4;
      for (std::size_t j = 0; j < J; ++j) {
        const kin::Quat b = geometry::load_quat(local.data() + 4 * j);
        const kin::Quat q = p < n_paths ? geometry::load_quat(candidates.data() + (p * J + j) * 4)
                            : j == 0    ? geometry::load_quat(db.site_orientations + (f * S + root_site) * 4) * mount_inv
                                        : geometry::load_quat(dbq + 4 * j);
        const kin::Vec3 v = kin::log_map(kin::conjugate(b) * kin::normalised(q));
        double* y = lr_y.data() + p * M + 3 * j;
        y[0] = v.x, y[1] = v.y, y[2] = v.z;
      }
    }
    lr_delta.resize(M);
    local_linear_correction(lr_x.data(), lr_y.data(), lr_u.data(), P, D, M, lr_at.data(),
                            s.ridge, lr_scratch, lr_delta.data(), cfg.local_regression_max_distance);
    if (s.smoothing < 1.0) {  // a causal low-pass of the correction
      if (lr_has_state)
        for (std::size_t k = 0; k < M; ++k) lr_delta[k] = lr_state[k] + s.smoothing * (lr_delta[k] - lr_state[k]);
      lr_state = lr_delta;
      lr_has_state = true;
    }
    for (std::size_t j = 0; j < J; ++j) {
      const double* d = lr_delta.data() + 3 * j;
      const kin::Quat q = geometry::load_quat(local.data() + 4 * j) * kin::exp_map({d[0], d[1], d[2]});
      geometry::store_quat(kin::normalised(q), local.data() + 4 * j);
    }
    s.skeleton->forward(local.data(), fk);
    for (std::size_t j = 0; j < J; ++j) {
      pose.joint_positions[3 * j] = fk.positions[j].x;
      pose.joint_positions[3 * j + 1] = fk.positions[j].y;
      pose.joint_positions[3 * j + 2] = fk.positions[j].z;
    }
  }

  /// The solver's pose over the candidates and its forward kinematics.
  void optimise(std::size_t n_paths, Search& s, kin::Vec3 velocity, double yaw_rate, double height) {
    const std::size_t S = n_db_sites, n_used = active.size();
    const float* free = db.free_accelerations;
    RootMotion root_motion;
    root_motion.velocity = velocity;
    root_motion.yaw_rate = yaw_rate;
    root_motion.height = height;
    root_motion.has_acceleration = true;
    site_acc.assign(3 * n_used, 0.0);
    for (std::size_t p = 0; p < n_paths; ++p) {
      const float* row = free + static_cast<std::size_t>(pose.database_frames[p]) * S * 3;
      const float* r = row + 3 * root_site;
      root_motion.acceleration = root_motion.acceleration + weights[p] * kin::Vec3{r[0], r[1], r[2]};
      for (std::size_t i = 0; i < n_used; ++i) {
        const float* a = row + 3 * s.sites[i];
        for (int c = 0; c < 3; ++c) site_acc[3 * i + static_cast<std::size_t>(c)] += weights[p] * static_cast<double>(a[c]);
      }
    }
    measured.resize(3 * n_used);
    for (std::size_t i = 0; i < n_used; ++i)
      for (int c = 0; c < 3; ++c) measured[3 * i + static_cast<std::size_t>(c)] = state[active[i]].last[c];
    s.solver->solve(candidates.data(), weights.data(), n_paths, nullptr, root_motion, measured.data(), local.data(),
                    site_acc.data());
    s.solver->skeleton().forward(local.data(), fk);
    for (std::size_t j = 0; j < n_nodes; ++j) {
      pose.joint_positions[3 * j] = fk.positions[j].x;
      pose.joint_positions[3 * j + 1] = fk.positions[j].y;
      pose.joint_positions[3 * j + 2] = fk.positions[j].z;
    }
  }

  /// Dead-reckon the root: heading from the yaw rates, position from the
  /// velocities, height from the candidates.
  void integrate_root(kin::Vec3 velocity, double yaw_rate, double height) {
    if (!has_root) {
      root = {0.0, height, 0.0};
      has_root = true;
    } else {
      yaw += yaw_rate * dt;
      root = root + dt * geometry::yaw_rotate(yaw, velocity);
      root.y = height;
    }
    const kin::Quat q = geometry::yaw_quat(yaw) * geometry::load_quat(local.data());
    geometry::store_quat(q, local.data());
    pose.root_translation = {root.x, root.y, root.z};
  }

  template <typename T>
  RunResult run(const T* readings, const double* orientations, const double* angular_velocities, std::size_t n_frames,
                std::optional<Smoothing> smoothing, const FrameCallback& on_frame) {
    const std::size_t S = cfg.sensors.size();
    const std::size_t J = n_nodes, width = 3 * cfg.sensors.size();
    RunResult out;
    out.n_frames = n_frames;
    out.n_nodes = J;
    out.rotations.reserve(n_frames * J * 4);
    out.root_translation.reserve(n_frames * 3);
    out.joint_positions.reserve(n_frames * J * 3);
    Filter live;
    if (smoothing) {
      live = std::move(filter);
      filter = Filter{*smoothing == Smoothing::kCausal, false, {}};
    }
    try {
      for (std::size_t t = 0; t < n_frames; ++t) {
        const FramePose& p = push(readings + t * width, orientations == nullptr ? nullptr : orientations + t * 4 * S,
                                  angular_velocities == nullptr ? nullptr : angular_velocities + t * 3 * S);
        out.rotations.insert(out.rotations.end(), p.rotations.begin(), p.rotations.end());
        out.root_translation.insert(out.root_translation.end(), p.root_translation.begin(), p.root_translation.end());
        out.joint_positions.insert(out.joint_positions.end(), p.joint_positions.begin(), p.joint_positions.end());
        out.database_frames.push_back(p.database_frames.at(0));
        out.costs.push_back(p.cost);
        out.reconstructed.push_back(p.reconstructed ? 1 : 0);
        for (const SensorDrop& d : p.dropped) out.drops.push_back({t, d.sensor, d.missing});
        if (on_frame) on_frame(t, p);
      }
    } catch (...) {
      if (smoothing) filter = std::move(live);
      throw;
    }
    if (smoothing) filter = std::move(live);
    return out;
  }
};

Reconstructor::Reconstructor(const Database& database, ReconstructorConfig config)
    : Reconstructor(motion_view(database), std::move(config)) {}
Reconstructor::Reconstructor(MotionView data, ReconstructorConfig config)
    : impl_(std::make_unique<Impl>(std::move(data), config)) {}
Reconstructor::~Reconstructor() = default;
Reconstructor::Reconstructor(Reconstructor&&) noexcept = default;
Reconstructor& Reconstructor::operator=(Reconstructor&&) noexcept = default;

const FramePose& Reconstructor::push(const float* readings) {
  InUse guard(impl_->busy);
  return impl_->push(readings);
}
const FramePose& Reconstructor::push(const double* readings) {
  InUse guard(impl_->busy);
  return impl_->push(readings);
}
void Reconstructor::push(const double* readings, FramePose& out) {
  InUse guard(impl_->busy);
  out = impl_->push(readings);
}
RunResult Reconstructor::run(const double* readings, std::size_t n_frames, std::optional<Smoothing> smoothing,
                             const FrameCallback& on_frame) {
  InUse guard(impl_->busy);
  return impl_->run(readings, nullptr, nullptr, n_frames, smoothing, on_frame);
}
RunResult Reconstructor::run(const float* readings, std::size_t n_frames, std::optional<Smoothing> smoothing,
                             const FrameCallback& on_frame) {
  InUse guard(impl_->busy);
  return impl_->run(readings, nullptr, nullptr, n_frames, smoothing, on_frame);
}
const FramePose& Reconstructor::push(const double* readings, const double* orientations) {
  InUse guard(impl_->busy);
  return impl_->push(readings, orientations);
}
void Reconstructor::push(const double* readings, const double* orientations, FramePose& out) {
  InUse guard(impl_->busy);
  out = impl_->push(readings, orientations);
}
RunResult Reconstructor::run(const double* readings, const double* orientations, std::size_t n_frames,
                             std::optional<Smoothing> smoothing, const FrameCallback& on_frame) {
  InUse guard(impl_->busy);
  return impl_->run(readings, orientations, nullptr, n_frames, smoothing, on_frame);
}
const FramePose& Reconstructor::push(const double* readings, const double* orientations,
                                     const double* angular_velocities) {
  InUse guard(impl_->busy);
  return impl_->push(readings, orientations, angular_velocities);
}
void Reconstructor::push(const double* readings, const double* orientations, const double* angular_velocities,
                         FramePose& out) {
  InUse guard(impl_->busy);
  out = impl_->push(readings, orientations, angular_velocities);
}
RunResult Reconstructor::run(const double* readings, const double* orientations, const double* angular_velocities,
                             std::size_t n_frames, std::optional<Smoothing> smoothing, const FrameCallback& on_frame) {
  InUse guard(impl_->busy);
  return impl_->run(readings, orientations, angular_velocities, n_frames, smoothing, on_frame);
}
void Reconstructor::reset() {
  InUse guard(impl_->busy);
  impl_->reset();
}
void Reconstructor::prepare(const std::vector<std::size_t>& sensors, bool orientations, bool angular_velocities) {
  impl_->prepare(sensors, orientations, angular_velocities);  // not InUse: it may run beside push()
}
ReconstructorStats Reconstructor::stats() const {
  InUse guard(impl_->busy);
  return impl_->stats();
}
const ReconstructorConfig& Reconstructor::config() const noexcept { return impl_->cfg; }
const MotionView& Reconstructor::data() const noexcept { return impl_->db; }
std::vector<std::size_t> Reconstructor::active_sensors() const {
  InUse guard(impl_->busy);
  return impl_->active;
}
std::size_t Reconstructor::n_nodes() const noexcept { return impl_->n_nodes; }

}  // namespace sparsemocap
