// Pose synthesis by energy minimisation (DESIGN.md 1.4 step 5b; Tautges et
// al. 2011): the pose of frame t is the minimiser of
//
//   E(x) = w_control E_control(x) + w_prior E_prior(x) + w_smooth E_smooth(x)
//
// over x, the rotation vectors of the free joints relative to the prior mean
// pose m (per free joint j: q_j = m_j exp(x_j); other nodes keep m_j).
//
// Inputs of a frame: K candidate poses q_k [K,J] (local quaternions, root
// rotation in the heading frame, as the database stores poses) with weights
// w_k >= 0 (e.g. from path costs; normalised to sum 1), the previous two
// output poses (t-2, t-1), the root motion of frame t (root velocity in the
// heading frame, yaw rate, height: e.g. the weighted mean of the candidates'),
// and the reading s^t [S,3] of the used sensors.
//
// Prior mean m. Per joint the weighted Karcher mean of the candidates: start
// from the sign-aligned chordal mean, then twice m_j <- m_j exp(sum_k w_k
// log(m_j^-1 q_kj)). Tangent vectors y_k = (log(m_j^-1 q_kj))_j over the free
// joints; ybar = sum_k w_k y_k (~0).
//
// Free joints. Nodes with children or with a used sensor site (a leaf
// without a site moves nothing), except, when K >= 2, joints whose rotation
// is identical (within 1e-7 rad) in every candidate (joints without degrees
// of freedom such as ASF's hip joints): those stay at m_j. n = 3 * free.
//
// (b) Prior: a local weighted PCA of the candidates in the tangent space,
//     C = sum_k w_k (y_k - ybar)(y_k - ybar)^T = U diag(l_i) U^T, and the
//     regularised Mahalanobis distance
//       E_prior = (x - ybar)^T P (x - ybar),
//       P = (1/eps) (I - U_m U_m^T) + U_m diag(1/(l_i + eps)) U_m^T,
//     with the top m = pca_components components (0 = all, rank <= K-1) and
//     eps = prior_epsilon (rad^2): directions outside the kept components
//     have variance eps. With all components P = (C + eps I)^-1, computed by
//     the Woodbury identity from a K x K system (no eigendecomposition);
//     with m > 0 from a Jacobi eigendecomposition of the K x K Gram matrix.
//
// (a) Control, ControlSource::kOutputSequence: the specific force each used
//     sensor would read for the output sequence (t-2, t-1, t). World trajectory in the heading frame of t-1
//     (the reconstructor's root motion integrated with the trapezoid rule,
//     exactly as accel_reconstruction.hpp re-simulates a database transition
//     a = t-2, b = t-1, c = t):
//       psi_a = -dt/2 (w_a + w_b), psi_b = 0, psi_c = dt/2 (w_b + w_c)
//       root_a.xz = -dt/2 (R_y(psi_a) v_a + v_b).xz,  root_b.xz = 0,
//       root_c.xz = dt/2 (v_b + R_y(psi_c) v_c).xz,   root_n.y = height_n
//       p_n = root_n + R_y(psi_n) p^h_n,   R_n = R_y(psi_n) R^h_n
//     (p^h, R^h: site position and sensor orientation relative to the root in
//     the heading frame, from forward kinematics of the pose of frame n,
//     skeleton_kinematics.hpp), p'' = (p_a - 2 p_b + p_c) / dt^2, and
//       E_control = sum_s w_s | R^T (p'' - g) - s |^2,   g = (0, -9.81, 0)
//     with the per-sensor weights w_s of the k-NN metric. The stencil fixes
//     which time the second difference is attributed to:
//       kCentral  (default) time t-1: R = R_b, compared with s^{t-1} (the
//                 previous reading; the solver keeps it). The readings are
//                 central differences centred on their frame (virtual
//                 sensors and database features alike), so this is the
//                 time-consistent choice: O(dt^2) error, and no guessing of
//                 the next frame. The pose of t enters through p_c only.
//       kBackward time t: R = R_c, compared with s^t: uses the newest reading
//                 and its gravity direction constrains the sensor's tilt at
//                 t, but p'' is the acceleration at t-1, a one-frame lag
//                 (O(dt) error, ~ jerk * dt).
//     A sensor whose reading is not finite (NaN) is left out of the term.
//     Root acceleration: when the caller gives one (RootMotion::acceleration,
//     e.g. the candidates' weighted mean free acceleration of the root site),
//     root_a = root_b = 0 and root_c = dt^2 a_root (t-1's from the history
//     for kCentral, t's rotated by R_y(psi_c) for kBackward): the root's
//     second difference is then not taken from per-frame candidate heights
//     and velocities, which jump between frames (on held-out HDM05 the truth
//     poses with the candidates' integrated root give 68 m/s^2 of control
//     distance, with their root acceleration 6.3, with the true root 2.5).
//   ControlSource::kGiven (the default, see "Defaults" below) takes p'' per
//     sensor from the caller instead (the candidates' weighted mean free
//     acceleration of each site, heading frame of t) and compares
//       R_t^T (p'' - g)  with s^t,   R_t = R^h_t (heading frame of t):
//     only the sensors' orientation (mostly their tilt against gravity)
//     depends on the pose; no history, no double integration.
//
// (c) Smoothness: E_smooth = sum_j |log(r_j^-1 q_j)|^2 over the free joints,
//     r_j = the previous output q_{t-1,j} (smooth_order 1: penalises the
//     angular velocity, which also damps the control term's double
//     integration), or its constant-angular-velocity extrapolation
//     q_{t-1} exp(log(q_{t-2}^-1 q_{t-1})) (smooth_order 2).
//
// Without two previous poses (the first frames of a stream) the control term
// is inactive; without one the smoothness term too.
//
// Minimisation: Levenberg-Marquardt from x = ybar (the prior mean), with
// analytic Jacobians (control: rotating joint j by d, in its own frame,
// moves a site of its subtree by (G_j d) x (p_site - p_j) and turns the
// sensor by G_j d; smoothness: J_r^-1(phi) J_r(x); both times J_r(x_j) for
// the parametrisation), the prior exactly quadratic. Normal equations
//   (H + lambda diag(H)) dx = -g,  H = J^T J + w_prior P,
// by a dense Cholesky (n ~ 90 on the HDM05 skeleton); a step is kept only
// when it lowers E (so E never increases), then lambda /= 3, else lambda *= 4.
// At most `iterations` steps (accepted or not); early stop when an accepted
// step lowers E by less than tolerance * E.
//
// Cost per solve: O(K J) for the mean and tangent vectors, O(n^2 K + K^3)
// for P, per iteration O(n^2 (S + n/6)) (J^T J and the Cholesky).
//
// Defaults (bench/bench_pose_solver.py heldout --takes all: HDM05, database
// without performer bd, the 62 takes of bd = 3341 frames at 30 fps, 4
// sensors, candidates = newest nodes of the Reconstructor's best paths;
// mean per-frame RMS joint error, cm; select = the best path's pose: 21.08):
//   K = 16, no control (prior mean + smoothing, w_smooth 3)        19.18
//   kOutputSequence, root acceleration given, w_control 1e-5 / 1e-4 / 1e-3
//                                                   19.22 / 19.65 / 22.45
//   kGiven, w_control 0.03, w_smooth 3, eps 1e-2: K = 16 19.01, K = 32 18.83
//   (w_control 0.1: 19.07-19.29; w_smooth 1 / 10: +0.05..0.12)
// The output-sequence control term does not help: the candidate means of
// consecutive frames are inconsistent by ~190 m/s^2 of second difference,
// and following the readings by double integration drifts; its useful
// weight is ~0. The given-acceleration term gains ~0.2 cm on top of the
// prior mean. Defaults: kGiven, w_control 0.03, w_prior 1, w_smooth 3,
// eps 1e-2, all PCA components, 5 iterations.
//
// Threads: a PoseSolver holds the stream's history (one per stream, like the
// neighbourhood graph); solve() is not thread-safe, the const methods are.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <vector>

#include "sparsemocap/accel_reconstruction.hpp"
#include "sparsemocap/skeleton_kinematics.hpp"

namespace sparsemocap {

/// Where the control term takes the sites' accelerations p'' from.
enum class ControlSource {
  /// p'' of the output sequence (t-2, t-1, t), the stencil's time (default).
  kOutputSequence,
  /// p'' given per frame by the caller (e.g. the candidates' weighted mean
  /// free acceleration of each site, heading frame of t): the term compares
  /// R_t^T (p'' - g) with s^t and constrains the sensors' orientation only
  /// (the gravity direction); no history needed, no double integration.
  kGiven,
};

/// Weights and iteration control of the pose solver.
struct PoseSolverConfig {
  double w_control = 0.03;      ///< weight of E_control, 1 / (m/s^2)^2
  double w_prior = 1.0;         ///< weight of E_prior (Mahalanobis, dimensionless)
  double w_smooth = 3.0;        ///< weight of E_smooth, 1 / rad^2
  std::size_t iterations = 5;   ///< LM iteration cap (>= 0; 0 returns the prior mean)
  double damping = 1e-3;        ///< initial LM lambda (> 0, relative to diag(H))
  std::size_t pca_components = 0;  ///< kept PCA components; 0 = all
  double prior_epsilon = 1e-2;  ///< eps (rad^2, > 0) added to the PCA eigenvalues
  int smooth_order = 1;         ///< 1 (velocity) or 2 (acceleration)
  AccelStencil stencil = AccelStencil::kCentral;
  ControlSource control_source = ControlSource::kGiven;
  double tolerance = 1e-4;      ///< relative energy decrease that ends the iterations

  /// Throws InvalidArgument for a negative or non-finite weight, damping or
  /// eps <= 0, a smooth_order other than 1 or 2, an unknown stencil, or a
  /// negative tolerance.
  void validate() const;
};

/// Root motion of one frame (heading frame of that frame).
struct RootMotion {
  kin::Vec3 velocity{};  ///< m/s
  double yaw_rate = 0.0;  ///< rad/s about +Y
  double height = 0.0;    ///< root Y, m
  /// Root acceleration (m/s^2, heading frame; e.g. the candidates' weighted
  /// mean free acceleration of the root site). When set, it replaces the
  /// second difference of the integrated root translation in the control
  /// term (see the file comment).
  bool has_acceleration = false;
  kin::Vec3 acceleration{};
};

/// The weighted energy terms at one point (E = control + prior + smooth).
struct EnergyTerms {
  double control = 0.0;  ///< w_control E_control
  double prior = 0.0;    ///< w_prior E_prior
  double smooth = 0.0;   ///< w_smooth E_smooth
  /// sqrt(E_control): the k-NN metric distance (m/s^2) between the simulated
  /// and the measured readings; 0 when the control term is inactive.
  double control_distance = 0.0;
  double total() const noexcept { return control + prior + smooth; }
};

/// What one solve did.
struct PoseSolveInfo {
  EnergyTerms before;  ///< at the prior mean (the start)
  EnergyTerms after;   ///< at the solution
  std::size_t iterations = 0;  ///< LM iterations run (accepted or rejected)
  std::size_t accepted = 0;    ///< accepted steps
  bool control_active = false;
  bool smooth_active = false;
  std::size_t n_parameters = 0;  ///< 3 * free joints
  std::size_t n_components = 0;  ///< PCA components with their own variance
  double damping = 0.0;          ///< final lambda
  std::vector<double> energy_history;  ///< E after each iteration (non-increasing)
};

/// The energy of one frame, as a function of the parameters x [n]. Built by
/// PoseSolver::prepare(); immutable; public so that tests can check the
/// Jacobians and callers can evaluate poses. It refers to the solver's
/// skeleton: do not use it after the solver is destroyed or moved.
class PoseProblem {
 public:
  std::size_t n_parameters() const noexcept { return 3 * free_.size(); }
  /// Residuals of the non-quadratic terms: 3 per used sensor (control) and 3
  /// per free joint (smoothness), scaled so that control + smooth = |r|^2.
  std::size_t n_residuals() const noexcept { return 3 * n_sensors_ + n_parameters(); }
  const std::vector<std::size_t>& free_joints() const noexcept { return free_; }
  const std::vector<kin::Quat>& mean_pose() const noexcept { return mean_; }
  /// ybar: the prior's centre, [n].
  const std::vector<double>& prior_centre() const noexcept { return centre_; }
  /// P (unweighted), row-major [n x n].
  const std::vector<double>& prior_matrix() const noexcept { return precision_; }
  std::size_t n_components() const noexcept { return n_components_; }
  bool control_active() const noexcept { return control_active_; }
  bool smooth_active() const noexcept { return smooth_active_; }
  const PoseSolverConfig& config() const noexcept { return cfg_; }

  /// The pose [J] of parameters x.
  void pose(const double* x, kin::Quat* out) const;
  /// The weighted terms at x.
  EnergyTerms energy(const double* x) const;
  /// r [n_residuals()] and, unless null, the Jacobian dr/dx, row-major
  /// [n_residuals() x n_parameters()] (overwritten).
  void residuals(const double* x, double* r, double* jacobian) const;

  /// Levenberg-Marquardt from x [n] (in: start, out: solution).
  PoseSolveInfo minimise(double* x) const;

 private:
  friend class PoseSolver;
  PoseProblem() = default;
  void evaluate(const double* x, double* r, double* jacobian, double* distance2) const;

  const SkeletonKinematics* skeleton_ = nullptr;
  PoseSolverConfig cfg_;
  double dt_ = 0.0;
  std::size_t n_sensors_ = 0;
  std::vector<std::size_t> sensor_sites_;  // used sites (indices into the skeleton's sites)
  std::vector<double> sqrt_weights_;       // per used sensor, 0 for a missing reading
  std::vector<std::size_t> free_;          // free joints
  std::vector<std::ptrdiff_t> param_of_;   // [J] first parameter of a free joint, -1 otherwise
  std::vector<kin::Quat> mean_;            // [J]
  std::vector<double> centre_;             // [n]
  std::vector<double> precision_;          // [n x n]
  std::size_t n_components_ = 0;
  // control
  bool control_active_ = false;
  double psi_c_ = 0.0;
  kin::Vec3 root_c_{};
  std::vector<kin::Vec3> p_ab_;        // per used sensor: p_a - 2 p_b (world, heading of t-1)
  std::vector<kin::Quat> r_b_;         // per used sensor: R_b (kCentral)
  std::vector<kin::Vec3> measured_;    // per used sensor: the reading compared with
  // smoothness
  bool smooth_active_ = false;
  std::vector<kin::Quat> smooth_ref_;  // [J] r_j
};

/// Energy-minimisation pose synthesis for one sensor stream.
class PoseSolver {
 public:
  /// `skeleton` with its sensor sites; `sites`: indices into skeleton.sites()
  /// of the used sensors, in the order of a reading's rows (distinct, >= 1);
  /// `weights`: one per used sensor (empty = all 1; finite, >= 0), the k-NN
  /// weights; `fps` > 0 the frame rate of the stream. Throws InvalidArgument.
  PoseSolver(SkeletonKinematics skeleton, std::vector<std::size_t> sites, std::vector<double> weights,
             double fps, PoseSolverConfig config = {});

  const SkeletonKinematics& skeleton() const noexcept { return skeleton_; }
  const std::vector<std::size_t>& sites() const noexcept { return sites_; }
  const std::vector<double>& weights() const noexcept { return weights_; }
  double fps() const noexcept { return fps_; }
  const PoseSolverConfig& config() const noexcept { return cfg_; }
  std::size_t n_sensors() const noexcept { return sites_.size(); }
  /// Frames held for the control and smoothness terms (0, 1 or 2).
  std::size_t history_length() const noexcept { return history_.size(); }

  /// The energy of frame t. `candidates` [K*J*4] x-first, root rotation in
  /// the heading frame; `candidate_weights` [K] (null = equal; finite >= 0,
  /// positive sum); `previous` [2*J*4] the output poses of t-2 and t-1 (null =
  /// the poses this solver returned); `measured` [S*3] the reading s^t of the
  /// used sensors (NaN rows: sensor missing). The root motion and readings of
  /// t-2 and t-1 come from the history (missing root motion = root's). Does
  /// not change the history. Throws InvalidArgument on bad input.
  /// `site_accelerations` [S*3] (heading frame of t, m/s^2): the p'' of the
  /// used sensors for ControlSource::kGiven (ignored otherwise; null there
  /// switches the control term off).
  PoseProblem prepare(const double* candidates, const double* candidate_weights, std::size_t n_candidates,
                      const double* previous, const RootMotion& root, const double* measured,
                      const double* site_accelerations = nullptr) const;

  /// prepare() + minimise from the prior mean; writes the pose [J*4] to
  /// `out` and appends (pose, root motion, reading) to the history.
  PoseSolveInfo solve(const double* candidates, const double* candidate_weights, std::size_t n_candidates,
                      const double* previous, const RootMotion& root, const double* measured, double* out,
                      const double* site_accelerations = nullptr);

  /// Forgets the history (a new stream).
  void reset() noexcept { history_.clear(); }

 private:
  struct Frame {
    std::vector<kin::Quat> pose;
    PoseKinematics kinematics;
    RootMotion root;
    std::vector<kin::Vec3> measured;  // per used sensor
  };

  SkeletonKinematics skeleton_;
  std::vector<std::size_t> sites_;
  std::vector<double> weights_;
  double fps_;
  PoseSolverConfig cfg_;
  std::deque<Frame> history_;  // oldest first, at most 2
};

}  // namespace sparsemocap
