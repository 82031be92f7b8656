// Energy-minimisation pose synthesis (formulas in
// cpp/include/sparsemocap/pose_solver.hpp).
#include "sparsemocap/pose_solver.hpp"
#include "sparsemocap/gravity.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>
#include <utility>

#include "sparsemocap/errors.hpp"
#include "symmetric_eigen.hpp"

namespace sparsemocap {
namespace {

using kin::Mat3;
using kin::Quat;
using kin::Vec3;

constexpr double kGravityY = kGravity[1];  // gravity.hpp
/// Rotation (rad) below which a joint counts as identical in all candidates.
constexpr double kFrozenAngle = 1e-7;
/// Karcher-mean refinements after the chordal mean.
constexpr int kMeanIterations = 2;

/// R_y(psi) about +Y (x' = c x + s z, z' = -s x + c z), as in
/// accel_reconstruction.cpp.
struct RotY {
  double c = 1.0, s = 0.0;
  explicit RotY(double psi) : c(std::cos(psi)), s(std::sin(psi)) {}
  Vec3 operator()(Vec3 v) const { return {c * v.x + s * v.z, v.y, -s * v.x + c * v.z}; }
};

Quat yaw_quat(double psi) { return kin::exp_map({0.0, psi, 0.0}); }

Vec3 horizontal(Vec3 v) { return {v.x, 0.0, v.z}; }

/// In-place Cholesky A = L L^T of a row-major n x n SPD matrix (lower
/// triangle overwritten by L). False when A is not positive definite.
bool cholesky(double* a, std::size_t n) {
  for (std::size_t j = 0; j < n; ++j) {
    double d = a[j * n + j];
    const double* aj = a + j * n;
    for (std::size_t k = 0; k < j; ++k) d -= aj[k] * aj[k];
    if (!(d > 0.0) || !std::isfinite(d)) return false;
    const double l = std::sqrt(d);
    a[j * n + j] = l;
    const double inv = 1.0 / l;
    for (std::size_t i = j + 1; i < n; ++i) {
      double* ai = a + i * n;
      double s = ai[j];
      for (std::size_t k = 0; k < j; ++k) s -= ai[k] * aj[k];
      ai[j] = s * inv;
    }
  }
  return true;
}

/// Solves L L^T x = b in place (b -> x) with the factor of cholesky().
void cholesky_solve(const double* l, std::size_t n, double* b) {
  for (std::size_t i = 0; i < n; ++i) {
    double s = b[i];
    for (std::size_t k = 0; k < i; ++k) s -= l[i * n + k] * b[k];
    b[i] = s / l[i * n + i];
  }
  for (std::size_t i = n; i-- > 0;) {
    double s = b[i];
    for (std::size_t k = i + 1; k < n; ++k) s -= l[k * n + i] * b[k];
    b[i] = s / l[i * n + i];
  }
}

Quat load_quat(const double* q, const char* what, std::size_t k, std::size_t j) {
  for (int c = 0; c < 4; ++c)
    if (!std::isfinite(q[c]))
      throw InvalidArgument(std::string("PoseSolver: ") + what + " " + std::to_string(k) + ", node " +
                            std::to_string(j) + " holds a non-finite value");
  return kin::normalised({q[0], q[1], q[2], q[3]});
}

}  // namespace

// ------------------------------------------------------------------ config

void PoseSolverConfig::validate() const {
  auto weight = [](double w, const char* name) {
    if (!std::isfinite(w) || w < 0.0)
      throw InvalidArgument(std::string("PoseSolver: ") + name + " must be finite and >= 0, got " +
                            std::to_string(w));
  };
  weight(w_control, "w_control");
  weight(w_prior, "w_prior");
  weight(w_smooth, "w_smooth");
  if (!std::isfinite(damping) || !(damping > 0.0))
    throw InvalidArgument("PoseSolver: damping must be finite and > 0, got " + std::to_string(damping));
  if (!std::isfinite(prior_epsilon) || !(prior_epsilon > 0.0))
    throw InvalidArgument("PoseSolver: prior_epsilon must be finite and > 0, got " +
                          std::to_string(prior_epsilon));
  if (smooth_order != 1 && smooth_order != 2)
    throw InvalidArgument("PoseSolver: smooth_order must be 1 or 2, got " + std::to_string(smooth_order));
  if (stencil != AccelStencil::kCentral && stencil != AccelStencil::kBackward)
    throw InvalidArgument("PoseSolver: unknown stencil");
  if (control_source != ControlSource::kOutputSequence && control_source != ControlSource::kGiven)
    throw InvalidArgument("PoseSolver: unknown control source");
  if (!std::isfinite(tolerance) || tolerance < 0.0)
    throw InvalidArgument("PoseSolver: tolerance must be finite and >= 0, got " + std::to_string(tolerance));
}

// ------------------------------------------------------------------ problem

void PoseProblem::pose(const double* x, Quat* out) const {
  for (std::size_t j = 0; j < mean_.size(); ++j) out[j] = mean_[j];
  for (std::size_t f = 0; f < free_.size(); ++f) {
    const std::size_t j = free_[f];
    out[j] = kin::normalised(mean_[j] * kin::exp_map({x[3 * f], x[3 * f + 1], x[3 * f + 2]}));
  }
}

void PoseProblem::evaluate(const double* x, double* r, double* jacobian, double* distance2) const {
  const std::size_t n = n_parameters();
  const std::size_t rows = n_residuals();
  std::fill(r, r + rows, 0.0);
  if (jacobian != nullptr) std::fill(jacobian, jacobian + rows * n, 0.0);
  if (distance2 != nullptr) *distance2 = 0.0;

  std::vector<Quat> q(mean_.size());
  pose(x, q.data());
  PoseKinematics k;
  skeleton_->forward(q.data(), k);
  std::vector<Mat3> jr(free_.size());
  if (jacobian != nullptr)
    for (std::size_t f = 0; f < free_.size(); ++f) jr[f] = kin::right_jacobian({x[3 * f], x[3 * f + 1], x[3 * f + 2]});

  if (control_active_) {
    const RotY ry(psi_c_);
    const Quat qy = yaw_quat(psi_c_);
    const double inv_dt2 = 1.0 / (dt_ * dt_);
    const double sw_c = std::sqrt(cfg_.w_control);
    const Vec3 g{0.0, kGravityY, 0.0};
    const auto& sites = skeleton_->sites();
    for (std::size_t u = 0; u < n_sensors_; ++u) {
      if (sqrt_weights_[u] == 0.0) continue;
      const std::size_t s = sensor_sites_[u];
      const Vec3 ph = k.site_positions[s];
      const bool given = cfg_.control_source == ControlSource::kGiven;
      const Vec3 v = given ? p_ab_[u] - g : inv_dt2 * (p_ab_[u] + root_c_ + ry(ph)) - g;
      const bool central = !given && cfg_.stencil == AccelStencil::kCentral;
      const Quat rc = central ? r_b_[u] : (given ? k.site_orientations[s] : qy * k.site_orientations[s]);
      const Vec3 raw = kin::rotate_inverse(rc, v) - measured_[u];
      if (distance2 != nullptr) *distance2 += sqrt_weights_[u] * sqrt_weights_[u] * kin::dot(raw, raw);
      const double scale = sw_c * sqrt_weights_[u];
      r[3 * u] = scale * raw.x;
      r[3 * u + 1] = scale * raw.y;
      r[3 * u + 2] = scale * raw.z;
      if (jacobian == nullptr || scale == 0.0) continue;
      // Walk from the site's joint to the root.
      std::size_t a = sites[s].joint;
      for (;;) {
        const std::ptrdiff_t p0 = param_of_[a];
        if (p0 >= 0) {
          const auto f = static_cast<std::size_t>(p0) / 3;
          Mat3 local;  // d raw / d delta (right perturbation of joint a)
          for (int e = 0; e < 3; ++e) {
            const Vec3 basis{e == 0 ? 1.0 : 0.0, e == 1 ? 1.0 : 0.0, e == 2 ? 1.0 : 0.0};
            const Vec3 wh = kin::rotate(k.orientations[a], basis);
            Vec3 df;
            if (given) {
              df = kin::rotate_inverse(rc, kin::cross(v, wh));
            } else {
              const Vec3 dv = inv_dt2 * ry(kin::cross(wh, ph - k.positions[a]));
              df = central ? kin::rotate_inverse(rc, dv) : kin::rotate_inverse(rc, dv + kin::cross(v, ry(wh)));
            }
            local(0, e) = scale * df.x;
            local(1, e) = scale * df.y;
            local(2, e) = scale * df.z;
          }
          const Mat3 block = local * jr[f];
          for (int i = 0; i < 3; ++i)
            for (int c = 0; c < 3; ++c)
              jacobian[(3 * u + static_cast<std::size_t>(i)) * n + static_cast<std::size_t>(p0) +
                       static_cast<std::size_t>(c)] = block(i, c);
        }
        if (a == 0) break;
        a = static_cast<std::size_t>(skeleton_->parents()[a]);
      }
    }
  }

  if (smooth_active_) {
    const double sw = std::sqrt(cfg_.w_smooth);
    const std::size_t base = 3 * n_sensors_;
    for (std::size_t f = 0; f < free_.size(); ++f) {
      const std::size_t j = free_[f];
      const Vec3 phi = kin::log_map(kin::conjugate(smooth_ref_[j]) * q[j]);
      r[base + 3 * f] = sw * phi.x;
      r[base + 3 * f + 1] = sw * phi.y;
      r[base + 3 * f + 2] = sw * phi.z;
      if (jacobian == nullptr || sw == 0.0) continue;
      const Mat3 block = kin::right_jacobian_inverse(phi) * jr[f];
      for (int i = 0; i < 3; ++i)
        for (int c = 0; c < 3; ++c)
          jacobian[(base + 3 * f + static_cast<std::size_t>(i)) * n + 3 * f + static_cast<std::size_t>(c)] =
              sw * block(i, c);
    }
  }
}

void PoseProblem::residuals(const double* x, double* r, double* jacobian) const {
  evaluate(x, r, jacobian, nullptr);
}

EnergyTerms PoseProblem::energy(const double* x) const {
  const std::size_t n = n_parameters();
  std::vector<double> r(n_residuals());
  double d2 = 0.0;
  evaluate(x, r.data(), nullptr, &d2);
  EnergyTerms e;
  const std::size_t nc = 3 * n_sensors_;
  for (std::size_t i = 0; i < nc; ++i) e.control += r[i] * r[i];
  for (std::size_t i = nc; i < r.size(); ++i) e.smooth += r[i] * r[i];
  double quad = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double di = x[i] - centre_[i];
    double row = 0.0;
    const double* pi = precision_.data() + i * n;
    for (std::size_t j = 0; j < n; ++j) row += pi[j] * (x[j] - centre_[j]);
    quad += di * row;
  }
  e.prior = cfg_.w_prior * quad;
  e.control_distance = control_active_ ? std::sqrt(d2) : 0.0;
  return e;
}

PoseSolveInfo PoseProblem::minimise(double* x) const {
  PoseSolveInfo info;
  info.control_active = control_active_;
  info.smooth_active = smooth_active_;
  info.n_parameters = n_parameters();
  info.n_components = n_components_;
  info.before = energy(x);
  const std::size_t n = n_parameters();
  const std::size_t m = n_residuals();
  const std::size_t nc = 3 * n_sensors_;
  double e = info.before.total();
  double lambda = cfg_.damping;
  std::vector<double> r(m), jac(m * n), h(n * n), g(n), step(n), xn(n);
  for (std::size_t it = 0; it < cfg_.iterations && n > 0; ++it) {
    evaluate(x, r.data(), jac.data(), nullptr);
    // H = J^T J + w_prior P, g = J^T r + w_prior P (x - c). The control rows
    // are dense, the smoothness rows 3x3 blocks on the diagonal.
    for (std::size_t i = 0; i < n * n; ++i) h[i] = cfg_.w_prior * precision_[i];
    for (std::size_t i = 0; i < n; ++i) {
      double s = 0.0;
      const double* pi = precision_.data() + i * n;
      for (std::size_t j = 0; j < n; ++j) s += pi[j] * (x[j] - centre_[j]);
      g[i] = cfg_.w_prior * s;
    }
    if (control_active_) {
      for (std::size_t row = 0; row < nc; ++row) {
        const double* jr = jac.data() + row * n;
        const double rv = r[row];
        if (rv == 0.0 && std::all_of(jr, jr + n, [](double v) { return v == 0.0; })) continue;
        for (std::size_t i = 0; i < n; ++i) {
          const double ji = jr[i];
          if (ji == 0.0) continue;
          g[i] += ji * rv;
          double* hi = h.data() + i * n;
          for (std::size_t j = 0; j < n; ++j) hi[j] += ji * jr[j];
        }
      }
    }
    if (smooth_active_) {
      for (std::size_t f = 0; f < n / 3; ++f) {
        for (std::size_t a = 0; a < 3; ++a) {
          const std::size_t row = nc + 3 * f + a;
          const double* jrow = jac.data() + row * n + 3 * f;
          for (std::size_t i = 0; i < 3; ++i) {
            g[3 * f + i] += jrow[i] * r[row];
            for (std::size_t j = 0; j < 3; ++j) h[(3 * f + i) * n + 3 * f + j] += jrow[i] * jrow[j];
          }
        }
      }
    }
    for (std::size_t i = 0; i < n; ++i) h[i * n + i] += lambda * h[i * n + i] + 1e-12;
    ++info.iterations;
    if (!cholesky(h.data(), n)) {
      lambda *= 4.0;
      info.energy_history.push_back(e);
      continue;
    }
    for (std::size_t i = 0; i < n; ++i) step[i] = -g[i];
    cholesky_solve(h.data(), n, step.data());
    double step_max = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      xn[i] = x[i] + step[i];
      step_max = std::max(step_max, std::abs(step[i]));
    }
    const double en = energy(xn.data()).total();
    if (en < e) {
      const double rel = (e - en) / std::max(e, std::numeric_limits<double>::min());
      std::copy(xn.begin(), xn.end(), x);
      e = en;
      ++info.accepted;
      lambda = std::max(lambda / 3.0, 1e-12);
      info.energy_history.push_back(e);
      if (rel < cfg_.tolerance) break;
    } else {
      lambda *= 4.0;
      info.energy_history.push_back(e);
      if (step_max < 1e-12) break;
    }
  }
  info.after = energy(x);
  info.damping = lambda;
  return info;
}

// ------------------------------------------------------------------ solver

PoseSolver::PoseSolver(SkeletonKinematics skeleton, std::vector<std::size_t> sites, std::vector<double> weights,
                       double fps, PoseSolverConfig config)
    : skeleton_(std::move(skeleton)), sites_(std::move(sites)), weights_(std::move(weights)), fps_(fps),
      cfg_(config) {
  cfg_.validate();
  if (!std::isfinite(fps_) || !(fps_ > 0.0))
    throw InvalidArgument("PoseSolver: fps must be finite and > 0, got " + std::to_string(fps_));
  if (sites_.empty()) throw InvalidArgument("PoseSolver: no sensor sites given");
  for (std::size_t a = 0; a < sites_.size(); ++a) {
    if (sites_[a] >= skeleton_.n_sites())
      throw InvalidArgument("PoseSolver: site index " + std::to_string(sites_[a]) + " out of range (the skeleton has " +
                            std::to_string(skeleton_.n_sites()) + " sites)");
    for (std::size_t b = 0; b < a; ++b)
      if (sites_[a] == sites_[b])
        throw InvalidArgument("PoseSolver: site index " + std::to_string(sites_[a]) + " given twice");
  }
  if (weights_.empty()) weights_.assign(sites_.size(), 1.0);
  if (weights_.size() != sites_.size())
    throw InvalidArgument("PoseSolver: " + std::to_string(weights_.size()) + " weights given for " +
                          std::to_string(sites_.size()) + " sensors");
  for (std::size_t s = 0; s < weights_.size(); ++s)
    if (!std::isfinite(weights_[s]) || weights_[s] < 0.0)
      throw InvalidArgument("PoseSolver: weight of sensor " + std::to_string(s) + " is " +
                            std::to_string(weights_[s]) + "; weights must be finite and >= 0");
}

PoseProblem PoseSolver::prepare(const double* candidates, const double* candidate_weights, std::size_t n_candidates,
                                const double* previous, const RootMotion& root, const double* measured,
                                const double* site_accelerations) const {
  if (candidates == nullptr || n_candidates == 0) throw InvalidArgument("PoseSolver: no candidate poses given");
  if (measured == nullptr) throw InvalidArgument("PoseSolver: no reading given");
  const Vec3 rv = root.velocity;
  const Vec3 ra = root.acceleration;
  if (!std::isfinite(rv.x) || !std::isfinite(rv.y) || !std::isfinite(rv.z) || !std::isfinite(root.yaw_rate) ||
      !std::isfinite(root.height) ||
      (root.has_acceleration && (!std::isfinite(ra.x) || !std::isfinite(ra.y) || !std::isfinite(ra.z))))
    throw InvalidArgument("PoseSolver: the root motion (velocity, yaw rate, height, acceleration) must be finite");
  const std::size_t nj = skeleton_.n_nodes();
  const std::size_t kc = n_candidates;

  PoseProblem pr;
  pr.skeleton_ = &skeleton_;
  pr.cfg_ = cfg_;
  pr.dt_ = 1.0 / fps_;
  pr.n_sensors_ = sites_.size();
  pr.sensor_sites_ = sites_;

  // Candidate weights, normalised.
  std::vector<double> w(kc, 1.0);
  double wsum = 0.0;
  for (std::size_t k = 0; k < kc; ++k) {
    if (candidate_weights != nullptr) w[k] = candidate_weights[k];
    if (!std::isfinite(w[k]) || w[k] < 0.0)
      throw InvalidArgument("PoseSolver: candidate weight " + std::to_string(k) + " is " + std::to_string(w[k]) +
                            "; weights must be finite and >= 0");
    wsum += w[k];
  }
  if (!(wsum > 0.0)) throw InvalidArgument("PoseSolver: the candidate weights sum to 0");
  for (double& v : w) v /= wsum;
  std::vector<Quat> cq(kc * nj);
  for (std::size_t k = 0; k < kc; ++k)
    for (std::size_t j = 0; j < nj; ++j) cq[k * nj + j] = load_quat(candidates + 4 * (k * nj + j), "candidate", k, j);
  const auto best = static_cast<std::size_t>(std::max_element(w.begin(), w.end()) - w.begin());

  // Prior mean: sign-aligned chordal mean, then Karcher refinements.
  pr.mean_.resize(nj);
  for (std::size_t j = 0; j < nj; ++j) {
    const Quat ref = cq[best * nj + j];
    Quat s{0.0, 0.0, 0.0, 0.0};
    for (std::size_t k = 0; k < kc; ++k) {
      const Quat& c = cq[k * nj + j];
      const double sg = kin::dot(c, ref) < 0.0 ? -w[k] : w[k];
      s = {s.x + sg * c.x, s.y + sg * c.y, s.z + sg * c.z, s.w + sg * c.w};
    }
    Quat m = kin::dot(s, s) > 1e-24 ? kin::normalised(s) : ref;
    for (int it = 0; it < kMeanIterations && kc > 1; ++it) {
      Vec3 d{};
      for (std::size_t k = 0; k < kc; ++k) d = d + w[k] * kin::log_map(kin::conjugate(m) * cq[k * nj + j]);
      m = kin::normalised(m * kin::exp_map(d));
    }
    pr.mean_[j] = m;
  }

  // Free joints and tangent vectors.
  std::vector<bool> has_site(nj, false);
  for (std::size_t s : sites_) has_site[skeleton_.sites()[s].joint] = true;
  pr.param_of_.assign(nj, -1);
  std::vector<Vec3> tangent;  // [K x free], filled per joint
  for (std::size_t j = 0; j < nj; ++j) {
    if (skeleton_.n_children(j) == 0 && !has_site[j]) continue;
    std::vector<Vec3> yj(kc);
    double spread = 0.0;
    for (std::size_t k = 0; k < kc; ++k) {
      yj[k] = kin::log_map(kin::conjugate(pr.mean_[j]) * cq[k * nj + j]);
      spread = std::max(spread, kin::norm(yj[k]));
    }
    if (kc >= 2 && spread <= kFrozenAngle) continue;
    pr.param_of_[j] = static_cast<std::ptrdiff_t>(3 * pr.free_.size());
    pr.free_.push_back(j);
    tangent.insert(tangent.end(), yj.begin(), yj.end());
  }
  const std::size_t nf = pr.free_.size();
  const std::size_t n = 3 * nf;
  // y_k as columns: Y[i * K + k], i < n.
  std::vector<double> y(n * kc);
  pr.centre_.assign(n, 0.0);
  for (std::size_t f = 0; f < nf; ++f)
    for (std::size_t k = 0; k < kc; ++k) {
      const Vec3 v = tangent[f * kc + k];
      y[(3 * f) * kc + k] = v.x;
      y[(3 * f + 1) * kc + k] = v.y;
      y[(3 * f + 2) * kc + k] = v.z;
      pr.centre_[3 * f] += w[k] * v.x;
      pr.centre_[3 * f + 1] += w[k] * v.y;
      pr.centre_[3 * f + 2] += w[k] * v.z;
    }
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t k = 0; k < kc; ++k) y[i * kc + k] = std::sqrt(w[k]) * (y[i * kc + k] - pr.centre_[i]);

  // Precision P of the regularised local PCA.
  const double eps = cfg_.prior_epsilon;
  std::vector<double> gram(kc * kc, 0.0);  // Y^T Y
  for (std::size_t i = 0; i < n; ++i) {
    const double* yi = y.data() + i * kc;
    for (std::size_t a = 0; a < kc; ++a) {
      if (yi[a] == 0.0) continue;
      for (std::size_t b = a; b < kc; ++b) gram[a * kc + b] += yi[a] * yi[b];
    }
  }
  for (std::size_t a = 0; a < kc; ++a)
    for (std::size_t b = 0; b < a; ++b) gram[a * kc + b] = gram[b * kc + a];
  double trace = 0.0;
  for (std::size_t a = 0; a < kc; ++a) trace += gram[a * kc + a];
  const double tiny = 1e-12 * std::max(trace, eps);
  pr.precision_.assign(n * n, 0.0);
  for (std::size_t i = 0; i < n; ++i) pr.precision_[i * n + i] = 1.0 / eps;
  const bool all = cfg_.pca_components == 0 || cfg_.pca_components >= kc;
  if (n > 0 && all) {
    // P = (1/eps) (I - Y (eps I + Y^T Y)^-1 Y^T)   (Woodbury)
    std::vector<double> a = gram;
    for (std::size_t i = 0; i < kc; ++i) a[i * kc + i] += eps;
    if (!cholesky(a.data(), kc)) throw InvalidArgument("PoseSolver: the candidate covariance is not finite");
    std::vector<double> z(kc);
    for (std::size_t i = 0; i < n; ++i) {  // row i of Y (eps I + G)^-1, times Y^T
      for (std::size_t k = 0; k < kc; ++k) z[k] = y[i * kc + k];
      cholesky_solve(a.data(), kc, z.data());
      for (std::size_t j = 0; j < n; ++j) {
        double s = 0.0;
        const double* yj = y.data() + j * kc;
        for (std::size_t k = 0; k < kc; ++k) s += z[k] * yj[k];
        pr.precision_[i * n + j] -= s / eps;
      }
    }
    // Symmetrise (rounding).
    for (std::size_t i = 0; i < n; ++i)
      for (std::size_t j = 0; j < i; ++j) {
        const double s = 0.5 * (pr.precision_[i * n + j] + pr.precision_[j * n + i]);
        pr.precision_[i * n + j] = pr.precision_[j * n + i] = s;
      }
    std::size_t rank = 0;
    for (std::size_t a2 = 0; a2 < kc; ++a2) rank += (w[a2] > 0.0) ? 1 : 0;
    pr.n_components_ = std::min(rank > 0 ? rank - 1 : 0, n);
  } else if (n > 0) {
    std::vector<double> vals, vecs;
    symmetric_eigen(gram, kc, vals, vecs);
    std::vector<double> u(n);
    for (std::size_t c = 0; c < cfg_.pca_components; ++c) {
      const double l = vals[c];
      if (!(l > tiny)) break;
      const double inv_s = 1.0 / std::sqrt(l);
      for (std::size_t i = 0; i < n; ++i) {
        double s = 0.0;
        for (std::size_t k = 0; k < kc; ++k) s += y[i * kc + k] * vecs[k * kc + c];
        u[i] = s * inv_s;
      }
      const double coef = 1.0 / eps - 1.0 / (l + eps);
      for (std::size_t i = 0; i < n; ++i)
        for (std::size_t j = 0; j < n; ++j) pr.precision_[i * n + j] -= coef * u[i] * u[j];
      ++pr.n_components_;
    }
  }

  // The previous poses (t-2, t-1) and their kinematics.
  std::vector<const Frame*> hist;
  for (const Frame& f : history_) hist.push_back(&f);
  std::vector<std::vector<Quat>> prev_pose;
  std::vector<PoseKinematics> prev_kin;
  if (previous != nullptr) {
    for (std::size_t p = 0; p < 2; ++p) {
      std::vector<Quat> qp(nj);
      for (std::size_t j = 0; j < nj; ++j) qp[j] = load_quat(previous + 4 * (p * nj + j), "previous pose", p, j);
      PoseKinematics kp;
      skeleton_.forward(qp.data(), kp);
      prev_pose.push_back(std::move(qp));
      prev_kin.push_back(std::move(kp));
    }
  } else {
    for (const Frame* f : hist) {
      prev_pose.push_back(f->pose);
      prev_kin.push_back(f->kinematics);
    }
  }
  const std::size_t n_prev = prev_pose.size();
  // Root motion of t-2 (a) and t-1 (b): from the history, else frame t's.
  const RootMotion& rm_b = !hist.empty() ? hist.back()->root : root;
  const RootMotion& rm_a = hist.size() >= 2 ? hist[hist.size() - 2]->root : rm_b;

  // Control term.
  const bool central = cfg_.stencil == AccelStencil::kCentral;
  const bool have_reading = central ? !hist.empty() : true;
  const bool given = cfg_.control_source == ControlSource::kGiven;
  pr.control_active_ = given ? site_accelerations != nullptr : n_prev >= 2 && have_reading;
  pr.sqrt_weights_.assign(sites_.size(), 0.0);
  pr.p_ab_.assign(sites_.size(), Vec3{});
  pr.r_b_.assign(sites_.size(), Quat{});
  pr.measured_.assign(sites_.size(), Vec3{});
  if (pr.control_active_ && given) {
    // p'' given in the heading frame of t, compared with s^t in the sensor
    // frame of t: stored in p_ab_ (see evaluate()).
    for (std::size_t u = 0; u < sites_.size(); ++u) {
      const double* a = site_accelerations + 3 * u;
      const Vec3 reading{measured[3 * u], measured[3 * u + 1], measured[3 * u + 2]};
      const bool ok = std::isfinite(reading.x) && std::isfinite(reading.y) && std::isfinite(reading.z) &&
                      std::isfinite(a[0]) && std::isfinite(a[1]) && std::isfinite(a[2]);
      pr.p_ab_[u] = ok ? Vec3{a[0], a[1], a[2]} : Vec3{};
      pr.measured_[u] = ok ? reading : Vec3{};
      pr.sqrt_weights_[u] = ok ? std::sqrt(weights_[u]) : 0.0;
    }
  } else if (pr.control_active_) {
    const double h = 0.5 * pr.dt_;
    const double psi_a = -h * (rm_a.yaw_rate + rm_b.yaw_rate);
    pr.psi_c_ = h * (rm_b.yaw_rate + root.yaw_rate);
    const RotY ry_a(psi_a), ry_c(pr.psi_c_);
    const Vec3 vb = horizontal(rm_b.velocity);
    const Vec3 step_a = h * (ry_a(horizontal(rm_a.velocity)) + vb);
    const Vec3 root_a{-step_a.x, rm_a.height, -step_a.z};
    const Vec3 root_b{0.0, rm_b.height, 0.0};
    const Vec3 step_c = h * (vb + ry_c(horizontal(root.velocity)));
    pr.root_c_ = {step_c.x, root.height, step_c.z};
    Vec3 root_a_used = root_a, root_b_used = root_b;
    // A given root acceleration replaces the root's second difference: the
    // acceleration at the stencil's time (t-1: the history's, else frame t's;
    // t: frame t's), rotated into the heading of t-1.
    const RootMotion& acc_src = central && !hist.empty() && hist.back()->root.has_acceleration ? hist.back()->root : root;
    if (acc_src.has_acceleration) {
      const Vec3 acc = central && &acc_src != &root ? acc_src.acceleration : ry_c(acc_src.acceleration);
      root_a_used = {0.0, 0.0, 0.0};
      root_b_used = {0.0, 0.0, 0.0};
      pr.root_c_ = (pr.dt_ * pr.dt_) * acc;
    }
    const PoseKinematics& ka = prev_kin[n_prev - 2];
    const PoseKinematics& kb = prev_kin[n_prev - 1];
    for (std::size_t u = 0; u < sites_.size(); ++u) {
      const std::size_t s = sites_[u];
      const Vec3 pa = root_a_used + ry_a(ka.site_positions[s]);
      const Vec3 pb = root_b_used + kb.site_positions[s];
      pr.p_ab_[u] = pa - 2.0 * pb;
      pr.r_b_[u] = kb.site_orientations[s];
      const Vec3 reading = central ? hist.back()->measured[u]
                                   : Vec3{measured[3 * u], measured[3 * u + 1], measured[3 * u + 2]};
      const bool ok = std::isfinite(reading.x) && std::isfinite(reading.y) && std::isfinite(reading.z);
      pr.measured_[u] = ok ? reading : Vec3{};
      pr.sqrt_weights_[u] = ok ? std::sqrt(weights_[u]) : 0.0;
    }
  }

  // Smoothness term.
  pr.smooth_active_ = n_prev >= 1;
  if (pr.smooth_active_) {
    const std::vector<Quat>& last = prev_pose[n_prev - 1];
    pr.smooth_ref_ = last;
    if (cfg_.smooth_order == 2 && n_prev >= 2) {
      const std::vector<Quat>& before = prev_pose[n_prev - 2];
      for (std::size_t j = 0; j < nj; ++j)
        pr.smooth_ref_[j] = kin::normalised(last[j] * kin::exp_map(kin::log_map(kin::conjugate(before[j]) * last[j])));
    }
  }
  return pr;
}

PoseSolveInfo PoseSolver::solve(const double* candidates, const double* candidate_weights, std::size_t n_candidates,
                                const double* previous, const RootMotion& root, const double* measured, double* out,
                                const double* site_accelerations) {
  const PoseProblem pr =
      prepare(candidates, candidate_weights, n_candidates, previous, root, measured, site_accelerations);
  std::vector<double> x = pr.prior_centre();
  PoseSolveInfo info = pr.minimise(x.data());
  Frame frame;
  frame.pose.resize(skeleton_.n_nodes());
  pr.pose(x.data(), frame.pose.data());
  skeleton_.forward(frame.pose.data(), frame.kinematics);
  frame.root = root;
  frame.measured.resize(sites_.size());
  for (std::size_t u = 0; u < sites_.size(); ++u)
    frame.measured[u] = {measured[3 * u], measured[3 * u + 1], measured[3 * u + 2]};
  for (std::size_t j = 0; j < frame.pose.size(); ++j) {
    Quat q = frame.pose[j];
    if (q.w < 0.0) q = {-q.x, -q.y, -q.z, -q.w};
    out[4 * j] = q.x;
    out[4 * j + 1] = q.y;
    out[4 * j + 2] = q.z;
    out[4 * j + 3] = q.w;
  }
  history_.push_back(std::move(frame));
  while (history_.size() > 2) history_.pop_front();
  return info;
}

}  // namespace sparsemocap
