// The online pipeline in one object (DESIGN.md 1.4): one sensor frame in,
// one full-body pose out.
//
// Per push, for the active sensors S' (those with a valid or held sample):
//   1. k-NN search of the features in the database's (KdTree): the reading
//      s_t [3 S'] followed, per gain a of feature_lowpass, by its causal
//      low-pass l_t = a s_t + (1 - a) l_{t-1} (l_0 = s_0), run per sensor over
//      the stream (held samples included) and per clip over the database
//      (feature_filter.hpp); each low-passed block weighs lowpass_weight
//      times the sensor's weight;
//      With orientations (push / run given sensor -> world quaternions, and
//      every database stores site_orientations), the features end with
//      each active sensor's orientation in the body heading frame
//      (orientation_features() of feature_filter.hpp: 9 rotation-matrix
//      entries per sensor, times orientation_weight), the heading from
//      the sensors of orientation_heading (default: a sensor on the root
//      node, the pelvis, when there is one; else the two ankles; else every
//      active sensor). Without orientations nothing changes;
//      With angular velocities (a gyroscope's rates, rad/s, sensor frame,
//      pushed as a third input), the features end with each active
//      sensor's rates, causally low-passed (angular_velocity_lowpass) and
//      times angular_velocity_weight; the database's rates are those of its
//      stored orientations (angular_velocity_rows(), feature_filter.hpp).
//      A 6-axis IMU (accelerometer and gyroscope, no fusion) gives them
//      without orientations;
//   2. the neighbourhood graph links the hits into paths (temporal and
//      acceleration-reconstruction edges, graph.hpp);
//   3. pose synthesis from the best paths' newest nodes p = 1..P, weights
//      (BlendWeighting) w_p = exp(-((cost_p - min cost) / blend_sigma)^2) or
//      1 / (cost_p + 1e-6), normalised:
//        select    per joint the sign-aligned chordal mean of the P poses
//                  (signs aligned to the best path's quaternion, weighted sum,
//                  normalised; P = 1 is the best path's pose), joint
//                  positions the weighted mean of the database's;
//        optimise  PoseSolver (pose_solver.hpp) over the P poses with weights
//                  w_p, the weighted root motion, the held readings, the
//                  weighted mean free acceleration of the root site and of
//                  each used site; positions by forward kinematics;
//      the root rotation of every candidate is the root site's stored
//      orientation times the inverse of its mount: the root's rotation in
//      the heading frame;
//   4. causal smoothing (Smoothing::kCausal): smoothing_stages filters in
//      series, each per joint q_t = normalise((1 - alpha) q_{t-1} + alpha
//      q'_t), q' sign-aligned to q_{t-1} (lag stages (1 - alpha) / alpha
//      frames);
//   5. the root's dead reckoning: heading yaw += yaw_rate dt, position +=
//      R_y(yaw) v dt, height from the candidates (the first frame starts at
//      (0, height, 0) with yaw 0); the root rotation becomes R_y(yaw) q_0.
//      An estimate: accelerations carry no global position or heading.
//
// Gaps. A sensor whose sample is not finite keeps its last good sample for up
// to max_gap frames; after that it is dropped (reported once in
// FramePose::dropped) and the search restarts on a fresh window of the
// remaining sensors; when it delivers again it rejoins (again a fresh
// window). Trees, graphs and solvers are built per sensor subset on first
// use and cached. A frame where no sensor is active repeats the previous
// pose (FramePose::held); before any sensor has delivered it throws
// SensorError.
//
// Threads: one Reconstructor per stream; it is not thread-safe. Concurrent
// calls on one instance are detected and throw ReconstructionError instead
// of corrupting the state. prepare() is the exception: it may build a sensor
// subset's search on another thread beside push().
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "sparsemocap/database.hpp"
#include "sparsemocap/graph.hpp"
#include "sparsemocap/gravity.hpp"
#include "sparsemocap/pose_solver.hpp"

namespace sparsemocap {

/// How the pose is synthesised from the best paths.
enum class PoseMode {
  kSelect,    ///< cost-weighted blend of the best `blend` paths' poses
  kOptimise,  ///< the PoseSolver's energy minimisation over them
};

/// Live smoothing of the output rotations.
enum class Smoothing {
  kNone,
  kCausal,  ///< exponential filter, lag (1 - alpha) / alpha frames
};

/// How the blended paths' poses are weighted by their costs c.
enum class BlendWeighting {
  kKernel,   ///< exp(-((c - c_min) / blend_sigma)^2)
  kInverse,  ///< 1 / (c + 1e-6) (the rule before issue 10)
};

/// The sensors of a stream when none are given: lwrist rwrist lankle rankle.
const std::vector<std::string>& default_sensors();

/// k-NN weight of a sensor when ReconstructorConfig::weights is empty: 2 for
/// the ankles (lankle, rankle), 1 for every other site (issue 10).
double default_sensor_weight(const std::string& sensor);

/// The neighbourhood-graph settings of the Reconstructor's defaults
/// (GraphConfig's with n_paths 64).
GraphConfig default_reconstructor_graph();

/// The settings whose defaults depend on the number of sensors of a stream.
struct SensorCountDefaults {
  double alpha = 0.5;        ///< ReconstructorConfig::smoothing_alpha
  std::size_t stages = 2;    ///< ReconstructorConfig::smoothing_stages
  double spread = 0.0;       ///< ReconstructorConfig::smoothing_spread
  double blend_sigma = 3.0;  ///< ReconstructorConfig::blend_sigma
};

/// The defaults that follow the number of sensors (issue 10: jitter at
/// most 2x the truth's; docs/accuracy.md (o) and (s); HDM05 full folds,
/// leave one performer out / one take out, against the session-7 defaults):
///   1 sensor:  3 filter stages of gain 0.6, spread 0.3 m, blend sigma 2
///              (32.01 / 21.06 -> 31.69 / 20.54 cm, jitter 185 / 165 m/s^3
///              against 2 x 117);
///   2 sensors: 2 stages of gain 0.5, spread 0.3 m, blend sigma 2 (30.32 /
///              16.68 -> 29.90 / 16.07 cm, jitter 211 / 185);
///   3 or more: 2 stages of gain 0.5, no spread (63 ms lag), sigma 3.
/// With fewer sensors the candidates disagree more and their switching
/// shakes the output; the spread-adaptive gain smooths exactly then. Their
/// path costs have fewer terms, so the cost gaps are smaller and a narrower
/// kernel (sigma 2) separates the candidates as sigma 3 does for more.
SensorCountDefaults sensor_count_defaults(std::size_t n_sensors);

/// Every setting of the pipeline, with the one set of defaults.
/// bench/sweep_parameters.py on a held-out HDM05 performer chose max_step 2,
/// window 8; issue 10 (bench/accuracy, docs/accuracy.md; HDM05 folds, 4
/// sensors) the rest: features = readings + low-passes 0.3 and 0.1 (weight
/// 2), ankles weighted 2, a kernel blend of 64 paths (sigma 3), two
/// smoothing stages of gain 0.5 (63 ms lag): leave one performer out 20.15
/// -> 19.41 cm, leave one take out 12.83 -> 11.68 cm, jitter 1143 / 887 ->
/// 211 / 152 m/s^3 (truth 117); session 8: k 1024 and the local correction
/// without orientations, 18.92 / 11.35 cm, jitter 205 / 155.
struct ReconstructorConfig {
  /// Candidate poses in mode optimise: n_paths and blend are raised to at
  /// least this (the solver's prior is the distribution of many poses).
  static constexpr std::size_t kOptimiseCandidates = 32;

  std::vector<std::string> sensors = default_sensors();  ///< rows of a reading, in order
  /// k-NN weight per sensor (empty = default_sensor_weight() each; finite >= 0)
  std::vector<double> weights;
  /// Nearest neighbours per frame, in [1, database frames] (1024 since
  /// session 8, 512 before: more hits give the blend and the correction
  /// more candidates near the query and lower the jitter; 2048 lowers it
  /// more but costs about 5x the time per frame on a 412k-frame database;
  /// docs/accuracy.md (s)).
  std::size_t k = 1024;
  std::size_t blend = 64;       ///< best paths whose poses are blended, in [1, graph.n_paths]
  PoseMode mode = PoseMode::kSelect;
  Smoothing smoothing = Smoothing::kCausal;
  double smoothing_alpha = 0.5;  ///< filter gain in (0, 1]; 1 = no smoothing
  std::size_t smoothing_stages = 2;  ///< causal filters in series, >= 1
  /// Spread-adaptive gain (0 = off): each frame's gain is smoothing_alpha *
  /// s^2 / (s^2 + d^2), d the weighted RMS distance of the blended paths'
  /// joint positions from their mean (m) and s this value (m): the output
  /// follows the candidates when they agree and smooths more when they
  /// disagree, where switching between them makes it shake. Finite >= 0.
  double smoothing_spread = 0.0;
  std::size_t max_gap = 5;       ///< frames a sensor may miss before it is dropped
  /// Gains in (0, 1] of the causal low-passes searched with the readings
  /// (one feature block each); empty = the readings only.
  std::vector<double> feature_lowpass = {0.3, 0.1};
  double lowpass_weight = 2.0;   ///< weight of each low-passed block (finite >= 0)
  /// Scale of the orientation features (m/s^2 of search distance per unit
  /// of a rotation-matrix entry; the k-d tree weight is its square), used
  /// when orientations are pushed; finite > 0.
  double orientation_weight = 20.0;
  /// Sensors whose mean heading (twist about the vertical) is the frame of
  /// the orientation features; empty = auto (root-node sensors, else
  /// lankle + rankle, else every active sensor). Each must be in sensors.
  std::vector<std::string> orientation_heading;
  /// Graph window of a stream with orientations (0 = graph.window): the
  /// orientation features make single frames more telling, and shorter
  /// paths follow them better (HDM05 screen folds, weight 20: window 4
  /// against 8 gives 16.97 / 9.94 against 17.54 / 10.05 cm). 0 or >= 2, and
  /// at least graph.min_path when that is set.
  std::size_t orientation_window = 4;
  /// Scale of the angular-velocity features (m/s^2 of search distance per
  /// rad/s; the k-d tree weight is its square), used when angular
  /// velocities are pushed; finite > 0. HDM05 folds, 4 sensors, no
  /// orientation (docs/accuracy.md (k)): 4 with the low-pass 0.5 was the
  /// best of 3-6 on the screen subset.
  double angular_velocity_weight = 4.0;
  /// Gain in (0, 1] of the causal low-pass of the angular velocities (the
  /// features use the low-pass only; 1 = the rates as given): a rate is a
  /// differenced signal on the database side, and the low-pass keeps its
  /// noise from switching the candidates.
  double angular_velocity_lowpass = 0.5;
  /// Work budget of a frame's k-NN search, in multiples of the median work
  /// of the stream's last search_history searches (same sensor subset); 0 =
  /// exact search at every frame. A search that reaches the budget stops
  /// (KdTree::query_bounded: the k nearest of the leaves it scanned), which
  /// bounds the slow frames of a sparse neighbourhood at about this many
  /// times a typical frame's search. Deterministic: the budget counts work,
  /// not time. Finite, 0 or >= 1. The default 3 with search_history 512
  /// (bench/bench_budget.py, bench/bench_latency.py, docs/performance.md,
  /// session 6): on 412k Bandai frames, k 256, it cuts 15-42 % of the
  /// searches, brings the p99 / median of the search work from 3.8-3.9
  /// (exact) to 1.4-2.0 and of a frame's time to 2.0-2.1 (4 and 6 sensors,
  /// in- and out-of-class takes), and changes the error by -0.12 to +0.19
  /// cm against the exact search; on the HDM05 folds the results are
  /// unchanged.
  double search_budget = 3.0;
  /// Searches whose median sets the budget: a stream's last ones, at its
  /// start (and after reset()) the work of as many of the database's own
  /// rows searched as queries (same subset); >= 1. A long history keeps a
  /// long hard stretch of a stream (motion far from the database) from
  /// raising its own budget: with the earlier 64 a 30-frame stretch of one
  /// out-of-class take moved the median up with it and kept the work's
  /// p99 / median at 2.3 whatever the factor (6 sensors).
  std::size_t search_history = 512;
  BlendWeighting blend_weighting = BlendWeighting::kKernel;
  double blend_sigma = 3.0;      ///< kernel width, m/s^2 of path cost (finite > 0)
  /// Local linear correction of the blended pose (mode select; issue 10,
  /// docs/accuracy.md (l)); 0 = off. A kernel average of the candidates is
  /// biased where their search features are not spread evenly around the
  /// query's; the blend is turned by the correction of a weighted ridge fit
  /// of the blended paths' poses (per joint, tangent vectors about the
  /// blend) on their newest rows' search features (relative to the query),
  /// from the blend's own mean feature to the query. The value is the ridge,
  /// relative to the mean variance of those features (finite >= 0; larger is
  /// a smaller correction). Joint positions then come from forward
  /// kinematics of the corrected rotations. This one is for streams without
  /// orientations: 3 since session 8 (with the readings block, 4 lags and
  /// a low-pass of 0.5 below and k 2048; HDM05 full folds, 4 sensors:
  /// docs/accuracy.md (s)); off before.
  double local_regression = 3.0;
  /// The same for a stream with orientations (default 3, with the fit on
  /// the orientation block over 128 paths, sigma 12 and the extrapolation
  /// limited to 3 standard deviations; since session 7). HDM05 folds, 4
  /// sensors: 16.92 / 9.87 cm without the correction (leave one performer /
  /// take out), 16.24 / 9.64 with the session-6 default (ridge 10, all
  /// blocks, 64 paths, sigma 6), the default now in docs/accuracy.md (n).
  double orientation_local_regression = 3.0;
  /// Kernel width of the fit's weights over the paths' costs (m/s^2 of path
  /// cost; 0 = blend_sigma); finite >= 0. Wider than the blend's 3: the fit
  /// needs the spread of more candidates (12 since session 7; 6 before).
  double local_regression_sigma = 12.0;
  /// Paths whose newest rows the fit runs over (the best ones; the graph
  /// reports at least this many when the correction is on; the blend keeps
  /// its `blend`); >= 2 (128 since session 7; 64 before).
  std::size_t local_regression_paths = 128;
  /// With orientations, fit on their block of the features only (not the
  /// readings and low-passes): a sensor's rotation is close to linear in its
  /// chain's local rotations over the candidates' spread. On by default since
  /// session 7, with local_regression_max_distance: without that limit, on a
  /// small database (3,000 frames, four classes) it was worse than no
  /// correction (14.27 -> 14.77 cm, one take +3.8).
  bool local_regression_orientation_block = true;
  /// Limit of the correction's extrapolation: the correction is scaled by
  /// min(1, this / d), d the length, in standard deviations of the
  /// candidates' (ridged) feature covariance, of the fit's move from the
  /// blend's mean feature to the query (local_regression.hpp); 0 = no
  /// limit; finite >= 0 (default 3; docs/accuracy.md (n)).
  double local_regression_max_distance = 3.0;
  /// Streams without orientations: fit on the newest readings' block only
  /// (not the low-passes; on since session 8). With the next two, the
  /// correction without orientations of docs/accuracy.md (n).
  bool local_regression_readings_block = true;
  /// Streams without orientations: each path's fitted features averaged
  /// over its newest this many nodes, node l back against the query l
  /// frames back (a low-pass of the feature difference along the path); 1 =
  /// the newest node only; >= 1 (4 since session 8). A stream with
  /// orientations fits the newest node only: 4 lags and the low-pass below
  /// cost it 0.35 / 0.13 cm (docs/accuracy.md (s)).
  std::size_t local_regression_lags = 4;
  /// Streams without orientations: gain of a causal exponential low-pass of
  /// the correction (its tangent vectors) over the frames; 1 = none; in (0,
  /// 1] (0.5 since session 8).
  double local_regression_smoothing = 0.5;
  GraphConfig graph = default_reconstructor_graph();  ///< the neighbourhood graph
  PoseSolverConfig solver{};     ///< mode optimise only

  /// Throws ReconstructionError naming the first bad field.
  void validate() const;
  /// The config as used: in mode optimise n_paths and blend raised to at
  /// least kOptimiseCandidates.
  ReconstructorConfig effective() const;
  /// The defaults for a stream of these sensors: `sensors` set and the
  /// settings of sensor_count_defaults(sensors.size()) (a
  /// default-constructed config has those of 3 or more sensors).
  static ReconstructorConfig for_sensors(std::vector<std::string> sensors);
};

/// What the Reconstructor reads of a motion database (docs/database-format.md)
/// as non-owning pointers and metadata: from a Database (motion_view()), or
/// filled by hand from in-memory arrays (e.g. a subset of a database's
/// clips). The arrays must outlive every Reconstructor built on the view;
/// `keep_alive` may own them (motion_view() keeps a copy of the Database).
struct MotionView {
  std::string path;  ///< for messages
  double fps = 0.0;
  std::size_t n_frames = 0;                ///< N
  std::vector<std::string> node_names;     ///< [J], node 0 the root
  std::vector<std::int64_t> node_parents;  ///< [J]
  std::vector<double> node_offsets;        ///< [J*3] m
  std::vector<SiteInfo> sites;             ///< [S]
  std::array<double, 3> gravity{kGravity[0], kGravity[1], kGravity[2]};  ///< the manifest's, m/s^2
  const float* accelerations = nullptr;       ///< [N,S,3] specific force, sensor frame
  const float* free_accelerations = nullptr;  ///< [N,S,3] heading frame
  const float* site_positions = nullptr;      ///< [N,S,3]
  const float* site_orientations = nullptr;   ///< [N,S,4]
  const float* root_velocity = nullptr;       ///< [N,3]
  const float* root_height = nullptr;         ///< [N]
  const float* root_yaw_rate = nullptr;       ///< [N]
  const float* rotations = nullptr;           ///< [N,J,4]
  const float* joint_positions = nullptr;     ///< [N,J,3]
  const std::int32_t* clip_index = nullptr;   ///< [N]
  std::shared_ptr<const void> keep_alive;

  std::size_t n_nodes() const noexcept { return node_names.size(); }
  std::size_t n_sites() const noexcept { return sites.size(); }
  /// Position of a site; throws InvalidArgument if unknown.
  std::size_t site_index(const std::string& name) const;
  std::vector<std::string> site_names() const;
  /// Rows [N, 3*|names|] of accelerations, sensors in the given order.
  std::vector<float> features(const std::vector<std::string>& names) const;
  KinematicsView kinematics() const noexcept;
  /// The skeleton with the named sites (in that order), for PoseSolver.
  SkeletonKinematics skeleton(const std::vector<std::string>& site_names) const;
  /// Throws InvalidArgument naming the first missing array or bad field.
  void check() const;
};

/// The view of a whole Database (it keeps a copy of `db`, so the mapped
/// arrays live as long as the view).
MotionView motion_view(const Database& db);

/// A sensor that left the search at a frame.
struct SensorDrop {
  std::size_t sensor = 0;   ///< index into config.sensors
  std::size_t missing = 0;  ///< frames it had been missing
};

/// The reconstruction of one frame. Owned by the Reconstructor and
/// overwritten by the next push or reset.
struct FramePose {
  std::size_t n_nodes = 0;            ///< J
  std::vector<double> rotations;      ///< [J*4] local x y z w; the root's carries the estimated heading
  std::array<double, 3> root_translation{};  ///< estimated root position, m (integrated)
  std::vector<double> joint_positions;  ///< [J*3] relative to the root, heading frame, m
  std::vector<std::int64_t> database_frames;  ///< newest database frame of each blended path, best first
  double cost = 0.0;                  ///< best path's cost (m/s^2)
  std::size_t path_length = 0;        ///< nodes on the best path
  bool reconstructed = false;         ///< the best path has a reconstruction edge
  std::vector<std::size_t> sensors;   ///< active sensors (indices into config.sensors)
  std::vector<SensorDrop> dropped;    ///< sensors dropped at this push
  bool held = false;                  ///< no sensor active: the previous pose repeated
};

/// Counters since construction or reset().
struct ReconstructorStats {
  GraphStats graph;            ///< the graphs' counters summed over sensor subsets (Table 1)
  std::uint64_t frames = 0;    ///< poses synthesised (held frames not counted)
  double search_seconds = 0.0;  ///< k-NN search, total
  double graph_seconds = 0.0;   ///< graph pushes, total
  double pose_seconds = 0.0;    ///< pose synthesis, smoothing and root, total
  std::uint64_t search_work = 0;    ///< the searches' work units (SearchWork), total
  std::uint64_t searches_cut = 0;   ///< searches stopped by search_budget
  /// graph.reconstructed_frames / frames (0 before the first frame).
  double ratio() const noexcept {
    return frames == 0 ? 0.0 : static_cast<double>(graph.reconstructed_frames) / static_cast<double>(frames);
  }
};

/// What run() produced: one row per input frame.
struct RunResult {
  std::size_t n_frames = 0, n_nodes = 0;
  std::vector<double> rotations;         ///< [T*J*4]
  std::vector<double> root_translation;  ///< [T*3]
  std::vector<double> joint_positions;   ///< [T*J*3]
  std::vector<std::int64_t> database_frames;  ///< [T] the best path's newest node
  std::vector<double> costs;             ///< [T]
  std::vector<std::uint8_t> reconstructed;  ///< [T] 0 / 1
  struct Drop {
    std::size_t frame = 0, sensor = 0, missing = 0;
  };
  std::vector<Drop> drops;  ///< every sensor drop, in order
};

class Reconstructor {
 public:
  /// Throws ReconstructionError for a bad config (config.validate(), k larger
  /// than the database, a sensor the database has no site for, no sensor site
  /// on the root node).
  explicit Reconstructor(const Database& database, ReconstructorConfig config = {});
  /// The same over any motion data (see MotionView).
  explicit Reconstructor(MotionView data, ReconstructorConfig config = {});
  ~Reconstructor();
  Reconstructor(Reconstructor&&) noexcept;
  Reconstructor& operator=(Reconstructor&&) noexcept;
  Reconstructor(const Reconstructor&) = delete;
  Reconstructor& operator=(const Reconstructor&) = delete;

  /// Reconstruct one frame: `readings` [S*3] specific force (m/s^2, sensor
  /// frame) in the order of config().sensors; a non-finite value marks the
  /// sensor's sample missing.
  const FramePose& push(const float* readings);
  const FramePose& push(const double* readings);
  /// As push(), copying the pose into `out` before the call returns (for
  /// callers that hand it to another thread or language).
  void push(const double* readings, FramePose& out);
  /// With orientations [S*4] (x-first sensor -> world quaternions, any
  /// heading, in the order of config().sensors; null = none): the search
  /// features include them. A sensor's sample is missing when its reading
  /// or its quaternion is not finite (or zero). Whether a stream has
  /// orientations is fixed by its first push after construction or reset();
  /// switching throws ReconstructionError.
  const FramePose& push(const double* readings, const double* orientations);
  void push(const double* readings, const double* orientations, FramePose& out);
  /// With angular velocities [S*3] too (rad/s, each sensor's own frame, in
  /// the order of config().sensors; null = none; `orientations` may be null
  /// for a 6-axis IMU): the search features include them. A sensor's sample
  /// is missing when any of its inputs is not finite. Whether a stream has
  /// angular velocities is fixed by its first push, like orientations.
  const FramePose& push(const double* readings, const double* orientations, const double* angular_velocities);
  void push(const double* readings, const double* orientations, const double* angular_velocities, FramePose& out);

  /// Called by run() after each frame with its index and pose.
  using FrameCallback = std::function<void(std::size_t, const FramePose&)>;

  /// A whole recording [T*S*3]. `smoothing`, when given, replaces the live
  /// smoothing for this run only (a fresh filter; the live filter's state is
  /// kept for later pushes). An exception thrown by `on_frame` ends the run.
  RunResult run(const double* readings, std::size_t n_frames, std::optional<Smoothing> smoothing = std::nullopt,
                const FrameCallback& on_frame = {});
  RunResult run(const float* readings, std::size_t n_frames, std::optional<Smoothing> smoothing = std::nullopt,
                const FrameCallback& on_frame = {});
  /// With orientations [T*S*4] (see push(); null = none).
  RunResult run(const double* readings, const double* orientations, std::size_t n_frames,
                std::optional<Smoothing> smoothing = std::nullopt, const FrameCallback& on_frame = {});
  /// With angular velocities [T*S*3] too (see push(); either may be null).
  RunResult run(const double* readings, const double* orientations, const double* angular_velocities,
                std::size_t n_frames, std::optional<Smoothing> smoothing = std::nullopt,
                const FrameCallback& on_frame = {});

  /// Forget the stream: windows, filter, gap state, root and counters.
  void reset();

  /// Build the search (features, k-d tree, graph) of a sensor subset now
  /// instead of at its first use (`sensors`: ascending indices into
  /// config().sensors; `orientations`: for a stream with orientations). A
  /// sensor that drops mid-stream switches to a subset whose tree otherwise
  /// costs about a second at that frame on a 400k-frame database. The only
  /// call that may run on another thread while the stream is pushed (e.g.
  /// the subsets without one sensor each, built in the background); the
  /// results are the same either way. Throws ReconstructionError for a bad
  /// index. `angular_velocities`: for a stream with angular velocities.
  void prepare(const std::vector<std::size_t>& sensors, bool orientations = false, bool angular_velocities = false);

  ReconstructorStats stats() const;
  /// The effective config (see ReconstructorConfig::effective()).
  const ReconstructorConfig& config() const noexcept;
  /// The motion data searched.
  const MotionView& data() const noexcept;
  /// The sensors currently searched (indices into config().sensors).
  std::vector<std::size_t> active_sensors() const;
  std::size_t n_nodes() const noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sparsemocap
