// Acceleration-reconstruction edges: the "geometric similarity G" step of
// Cui et al. 2017 (J. System Simulation 29(10)), which extends the online
// lazy neighbourhood graph of Tautges et al. 2011.
//
// Question answered. The k-NN hits i (column t-1) and j (column t) come from
// arbitrary database frames, possibly of different clips. If the database
// frames were played in the order pred(i), i, j, what would the
// accelerometers read, and how far is that from what they did read?
//
// Re-simulation (all in double precision, dt = 1/fps):
//   frames   a = pred(i) = i-1 when i-1 lies in the clip of i, else a = i
//            b = i, c = j
//   root     the heading of b is the reference: yaw psi_b = 0, root_b =
//            (0, h_b, 0). The root is integrated with the trapezoid rule
//            (the second-order form of docs/database-format.md's
//            "yaw += yaw_rate dt; root += R_y(yaw) v dt"):
//              psi_a = -dt/2 (w_a + w_b),   psi_c = +dt/2 (w_b + w_c)
//              root_a.xz = -dt/2 (R_y(psi_a) v_a + v_b).xz
//              root_c.xz = +dt/2 (v_b + R_y(psi_c) v_c).xz
//            heights straight from root_height (the vertical velocity is
//            unused); when a == b the step a -> b is zero.
//   site     p_n = root_n + R_y(psi_n) site_position_n
//   sensor   R_n = R_y(psi_n) site_orientation_n   (sensor -> world)
//   accel    p'' = (p_a - 2 p_b + p_c) / dt^2, the central second difference
//   force    f = R^T (p'' - g), g = (0, -9.81, 0)
// The stencil (AccelStencil) fixes the time that p'' is attributed to:
//   kCentral  (default) time t-1, the middle frame: R = R_b, and f is compared
//             with the reading s^{t-1}. The database's own accelerations are
//             central differences centred on their frame, so this is the
//             consistent choice (error O(dt^2)). The transition i -> j only
//             changes the second difference at i, so this is also where it
//             shows.
//   kBackward time t: R = R_c, compared with s^t (a one-frame lag, O(dt)).
// Distance: the metric of the k-NN search (knn.hpp), the weighted Euclidean
//   d = sqrt( sum_s w_s |f_s - s_s|^2 )  over the used sensors s, in m/s^2,
// not squared.
//
// Separable form (what makes the k x k step cheap). Because R_y(psi_c) =
// R_y(dt/2 w_b) R_y(dt/2 w_c), and rotations about +Y keep +Y and lengths,
// the distance is unchanged by rotating the residual into the world frame,
//   |f - s| = |p'' - g - R s| = |p_a - 2 p_b + p_c - g dt^2 - dt^2 R s| / dt^2,
// and that splits into a vector that depends on i only and one that depends
// on j only:
//   d^2 = sum_c (X_c(i) + Y_c(j))^2        c = 0 .. 3*n_sensors-1
// with sqrt(w_s) and fps^2 folded into X and Y. prepare_sources() and
// prepare_targets() compute X and Y once per node (O(k * n_sensors) per
// column); nearest_sources() is then a plain float32 loop of 2 * 3 *
// n_sensors multiply-adds per (i, j) pair over contiguous structure-of-arrays
// rows, auto-vectorised by the compiler across j.
//
// Complexity per pushed column: O(k) node preparations and O(k_i * k_j)
// pair evaluations, where k_j counts only the nodes that need an edge; over
// a whole window the pairs would be O(k^2 w^2), here every pair is evaluated
// at most once, when its later column arrives.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace sparsemocap {

/// Non-owning view of the per-frame sensor kinematics of a motion database
/// (docs/database-format.md), as filled from a Database or from numpy
/// arrays. N = n_frames, S = n_sites (7 canonical sites in a database).
/// The arrays must outlive every object that holds the view.
struct KinematicsView {
  std::size_t n_frames = 0;
  std::size_t n_sites = 0;
  const std::int32_t* clip_index = nullptr;  ///< [N] clip of each frame
  const float* site_positions = nullptr;     ///< [N,S,3] site minus root, heading frame, m
  const float* site_orientations = nullptr;  ///< [N,S,4] sensor -> heading frame, x y z w
  const float* root_velocity = nullptr;      ///< [N,3] heading frame, m/s
  const float* root_height = nullptr;        ///< [N] root Y, m
  const float* root_yaw_rate = nullptr;      ///< [N] heading rate about +Y, rad/s
  float fps = 0.0f;                          ///< database frame rate

  /// True when every array needed to re-simulate accelerations is set.
  bool has_sensor_kinematics() const noexcept;

  /// Throws InvalidArgument unless n_frames > 0, clip_index is set, fps is
  /// finite and > 0 and, when `need_sensor_kinematics`, n_sites > 0 and every
  /// other array is set.
  void validate(bool need_sensor_kinematics) const;
};

/// Which time the re-simulated second difference is attributed to (see the
/// file comment).
enum class AccelStencil {
  kCentral,   ///< middle frame i, compared with s^{t-1}
  kBackward,  ///< newest frame j, compared with s^t
};

/// Re-simulates the accelerations of a transition between two database
/// frames and measures them against a sensor reading. Immutable after
/// construction; all methods are const and thread-safe.
class AccelReconstructor {
 public:
  /// `sites`: indices into the view's sites (the query's sensor subset, in
  /// the order of the query vector); `weights`: one per used site (empty =
  /// all 1), finite and >= 0, the same weights as the k-NN search.
  /// Throws InvalidArgument on an invalid view, no sites, a site index out of
  /// range or repeated, or a bad weight vector.
  AccelReconstructor(const KinematicsView& kinematics, std::vector<std::size_t> sites,
                     std::vector<float> weights = {},
                     AccelStencil stencil = AccelStencil::kCentral);

  const KinematicsView& kinematics() const noexcept { return kin_; }
  const std::vector<std::size_t>& sites() const noexcept { return sites_; }
  const std::vector<float>& weights() const noexcept { return weights_; }
  AccelStencil stencil() const noexcept { return stencil_; }
  std::size_t n_sensors() const noexcept { return sites_.size(); }
  /// Length of a reading and of the X / Y vectors: 3 * n_sensors().
  std::size_t n_components() const noexcept { return 3 * sites_.size(); }

  /// The frame played before `i` in the re-simulation: i-1 when it lies in
  /// the clip of i, else i itself. Throws InvalidArgument when i is out of
  /// range.
  std::int64_t source_predecessor(std::int64_t i) const;

  /// Reference evaluation (direct formula, double precision): writes to
  /// `out` [3 * n_sensors] the specific force each used sensor would read, in
  /// its own frame, for the frames (pred(i), i, j) at the stencil's time.
  void specific_force(std::int64_t i, std::int64_t j, float* out) const;

  /// Weighted distance between specific_force(i, j) and `measured`
  /// [3 * n_sensors]: the reading s^{t-1} of i's column for kCentral, s^t of
  /// j's column for kBackward.
  float distance(std::int64_t i, std::int64_t j, const float* measured) const;

  /// Per-node precomputation for nodes of the earlier column ("sources").
  /// `measured` is that column's own reading (used by kCentral; may be null
  /// for kBackward). Writes X component-major: X[c * stride + n], n < count,
  /// c < n_components(); stride >= count.
  void prepare_sources(const std::int64_t* frames, std::size_t count, const float* measured,
                       float* X, std::size_t stride) const;

  /// Per-node precomputation for nodes of the later column ("targets").
  /// `measured` is that column's own reading (used by kBackward; may be null
  /// for kCentral). Same layout as prepare_sources().
  void prepare_targets(const std::int64_t* frames, std::size_t count, const float* measured,
                       float* Y, std::size_t stride) const;

  /// For every target m < ny, the source n < nx minimising
  /// d2 = sum_c (X[c*x_stride + n] + Y[c*y_stride + m])^2 (float32, c in
  /// order). Writes best_d2[m] (squared, to be square-rooted by the caller)
  /// and best_source[m]; ties go to the lower n. nx == 0 gives +inf and -1.
  static void nearest_sources(const float* X, std::size_t nx, std::size_t x_stride,
                              const float* Y, std::size_t ny, std::size_t y_stride,
                              std::size_t n_components, float* best_d2,
                              std::int32_t* best_source);

 private:
  void check_frame(std::int64_t f, const char* what) const;

  KinematicsView kin_;
  std::vector<std::size_t> sites_;
  std::vector<float> weights_;
  std::vector<double> sqrt_weights_;
  AccelStencil stencil_;
};

}  // namespace sparsemocap
