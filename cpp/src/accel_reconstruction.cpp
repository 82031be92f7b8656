// Acceleration-reconstruction edges: re-simulation of the accelerations of a
// transition between two database frames (formulas in
// cpp/include/sparsemocap/accel_reconstruction.hpp).
#include "sparsemocap/accel_reconstruction.hpp"
#include "sparsemocap/gravity.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "sparsemocap/errors.hpp"

namespace sparsemocap {
namespace {

constexpr double kGravityY = kGravity[1];  // gravity.hpp

struct Vec3 {
  double x, y, z;
};

Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}

/// R_y(psi): rotation about +Y (x' = c x + s z, z' = -s x + c z), with its
/// cosine and sine computed once.
struct RotY {
  double c = 1.0, s = 0.0;
  explicit RotY(double psi) : c(std::cos(psi)), s(std::sin(psi)) {}
  RotY(double cosine, double sine) : c(cosine), s(sine) {}
  Vec3 operator()(Vec3 v) const { return {c * v.x + s * v.z, v.y, -s * v.x + c * v.z}; }
  RotY inverse() const { return {c, -s}; }
};

/// A unit quaternion x y z w (normalised on load; a zero quaternion is
/// taken as the identity).
struct Quat {
  double x, y, z, w;
};

Quat load_quat(const float* q) {
  Quat r{q[0], q[1], q[2], q[3]};
  const double n = std::sqrt(r.x * r.x + r.y * r.y + r.z * r.z + r.w * r.w);
  if (!(n > 0.0) || !std::isfinite(n)) return {0.0, 0.0, 0.0, 1.0};
  return {r.x / n, r.y / n, r.z / n, r.w / n};
}

/// q v q*  (rotate a sensor-frame vector into the heading frame).
Vec3 rotate(const Quat& q, Vec3 v) {
  const Vec3 u{q.x, q.y, q.z};
  const Vec3 t = 2.0 * cross(u, v);
  return v + q.w * t + cross(u, t);
}

/// q* v q  (rotate a heading-frame vector into the sensor frame).
Vec3 rotate_inverse(const Quat& q, Vec3 v) { return rotate({-q.x, -q.y, -q.z, q.w}, v); }

Vec3 load3(const float* p) { return {p[0], p[1], p[2]}; }

/// Horizontal part of a heading-frame velocity.
Vec3 horizontal(const float* v) { return {v[0], 0.0, v[2]}; }

}  // namespace

bool KinematicsView::has_sensor_kinematics() const noexcept {
  return n_sites > 0 && site_positions != nullptr && site_orientations != nullptr &&
         root_velocity != nullptr && root_height != nullptr && root_yaw_rate != nullptr;
}

void KinematicsView::validate(bool need_sensor_kinematics) const {
  if (n_frames == 0) throw InvalidArgument("KinematicsView: n_frames is 0");
  if (n_frames > static_cast<std::size_t>(std::numeric_limits<std::int64_t>::max() / 64))
    throw InvalidArgument("KinematicsView: n_frames is too large");
  if (clip_index == nullptr) throw InvalidArgument("KinematicsView: clip_index is not set");
  if (!std::isfinite(fps) || !(fps > 0.0f))
    throw InvalidArgument("KinematicsView: fps must be finite and > 0, got " +
                          std::to_string(fps));
  if (need_sensor_kinematics) {
    if (n_sites == 0) throw InvalidArgument("KinematicsView: n_sites is 0");
    const char* missing = site_positions == nullptr      ? "site_positions"
                          : site_orientations == nullptr ? "site_orientations"
                          : root_velocity == nullptr     ? "root_velocity"
                          : root_height == nullptr       ? "root_height"
                          : root_yaw_rate == nullptr     ? "root_yaw_rate"
                                                         : nullptr;
    if (missing != nullptr)
      throw InvalidArgument(std::string("KinematicsView: ") + missing +
                            " is not set (needed for acceleration reconstruction)");
  }
}

AccelReconstructor::AccelReconstructor(const KinematicsView& kinematics,
                                       std::vector<std::size_t> sites,
                                       std::vector<float> weights, AccelStencil stencil)
    : kin_(kinematics), sites_(std::move(sites)), weights_(std::move(weights)), stencil_(stencil) {
  kin_.validate(true);
  if (stencil_ != AccelStencil::kCentral && stencil_ != AccelStencil::kBackward)
    throw InvalidArgument("AccelReconstructor: unknown stencil");
  if (sites_.empty()) throw InvalidArgument("AccelReconstructor: no sensor sites given");
  for (std::size_t a = 0; a < sites_.size(); ++a) {
    if (sites_[a] >= kin_.n_sites)
      throw InvalidArgument("AccelReconstructor: site index " + std::to_string(sites_[a]) +
                            " out of range (the kinematics have " +
                            std::to_string(kin_.n_sites) + " sites)");
    for (std::size_t b = 0; b < a; ++b)
      if (sites_[a] == sites_[b])
        throw InvalidArgument("AccelReconstructor: site index " + std::to_string(sites_[a]) +
                              " given twice");
  }
  if (weights_.empty()) weights_.assign(sites_.size(), 1.0f);
  if (weights_.size() != sites_.size())
    throw InvalidArgument("AccelReconstructor: " + std::to_string(weights_.size()) +
                          " weights given for " + std::to_string(sites_.size()) + " sensors");
  sqrt_weights_.resize(weights_.size());
  for (std::size_t s = 0; s < weights_.size(); ++s) {
    if (!std::isfinite(weights_[s]) || weights_[s] < 0.0f)
      throw InvalidArgument("AccelReconstructor: weight of sensor " + std::to_string(s) +
                            " is " + std::to_string(weights_[s]) +
                            "; weights must be finite and >= 0");
    sqrt_weights_[s] = std::sqrt(static_cast<double>(weights_[s]));
  }
}

void AccelReconstructor::check_frame(std::int64_t f, const char* what) const {
  if (f < 0 || static_cast<std::uint64_t>(f) >= kin_.n_frames)
    throw InvalidArgument(std::string("AccelReconstructor: ") + what + " frame " +
                          std::to_string(f) + " out of range [0, " +
                          std::to_string(kin_.n_frames) + ")");
}

std::int64_t AccelReconstructor::source_predecessor(std::int64_t i) const {
  check_frame(i, "source");
  if (i > 0 && kin_.clip_index[i - 1] == kin_.clip_index[i]) return i - 1;
  return i;
}

namespace {

/// The parts of the re-simulated trajectory that depend on the source frame
/// only (frames a = pred(i), b = i), in b's heading: psi_b = 0.
struct SourceState {
  double psi_a = 0.0;  // yaw of a relative to b
  Vec3 root_a{0, 0, 0};
  Vec3 root_b{0, 0, 0};
  Vec3 d_b{0, 0, 0};  // dt/2 * horizontal v_b: b's share of the step b -> c
  double alpha = 0.0;  // dt/2 * w_b: b's share of psi_c
};

SourceState source_state(const KinematicsView& k, std::size_t a, std::size_t b, double dt) {
  const double h = 0.5 * dt;
  SourceState s;
  const Vec3 vb = horizontal(k.root_velocity + 3 * b);
  s.root_b = {0.0, k.root_height[b], 0.0};
  if (a != b) {
    s.psi_a = -h * (static_cast<double>(k.root_yaw_rate[a]) + k.root_yaw_rate[b]);
    const Vec3 step = h * (RotY(s.psi_a)(horizontal(k.root_velocity + 3 * a)) + vb);
    s.root_a = {-step.x, k.root_height[a], -step.z};
  } else {
    s.root_a = s.root_b;
  }
  s.d_b = h * vb;
  s.alpha = h * k.root_yaw_rate[b];
  return s;
}

}  // namespace

void AccelReconstructor::specific_force(std::int64_t i, std::int64_t j, float* out) const {
  check_frame(i, "source");
  check_frame(j, "target");
  const double dt = 1.0 / static_cast<double>(kin_.fps);
  const double h = 0.5 * dt;
  const auto a = static_cast<std::size_t>(source_predecessor(i));
  const auto b = static_cast<std::size_t>(i);
  const auto c = static_cast<std::size_t>(j);
  const SourceState src = source_state(kin_, a, b, dt);
  // Target frame c: yaw and root after the trapezoid step b -> c.
  const double psi_c = h * (static_cast<double>(kin_.root_yaw_rate[b]) + kin_.root_yaw_rate[c]);
  const RotY rot_a(src.psi_a), rot_c(psi_c);
  const Vec3 step_c = src.d_b + h * rot_c(horizontal(kin_.root_velocity + 3 * c));
  const Vec3 root_c{step_c.x, kin_.root_height[c], step_c.z};
  const Vec3 g{0.0, kGravityY, 0.0};
  const std::size_t S = kin_.n_sites;
  for (std::size_t u = 0; u < sites_.size(); ++u) {
    const std::size_t s = sites_[u];
    const Vec3 pa = src.root_a + rot_a(load3(kin_.site_positions + 3 * (a * S + s)));
    const Vec3 pb = src.root_b + load3(kin_.site_positions + 3 * (b * S + s));
    const Vec3 pc = root_c + rot_c(load3(kin_.site_positions + 3 * (c * S + s)));
    const Vec3 acc = (1.0 / (dt * dt)) * (pa - 2.0 * pb + pc);
    // Sensor orientation at the stencil's time, then f = R^T (p'' - g).
    Vec3 f;
    if (stencil_ == AccelStencil::kCentral) {
      f = rotate_inverse(load_quat(kin_.site_orientations + 4 * (b * S + s)), acc - g);
    } else {
      // R = R_y(psi_c) q_c, so R^T v = q_c* (R_y(-psi_c) v).
      f = rotate_inverse(load_quat(kin_.site_orientations + 4 * (c * S + s)),
                         rot_c.inverse()(acc - g));
    }
    out[3 * u + 0] = static_cast<float>(f.x);
    out[3 * u + 1] = static_cast<float>(f.y);
    out[3 * u + 2] = static_cast<float>(f.z);
  }
}

float AccelReconstructor::distance(std::int64_t i, std::int64_t j, const float* measured) const {
  if (measured == nullptr) throw InvalidArgument("AccelReconstructor: measured is null");
  // Small fixed buffer: up to 64 sensors without allocation, else a vector.
  constexpr std::size_t kStack = 64 * 3;
  float stack_buf[kStack];
  std::vector<float> heap_buf;
  float* f = stack_buf;
  if (n_components() > kStack) {
    heap_buf.resize(n_components());
    f = heap_buf.data();
  }
  specific_force(i, j, f);
  double d2 = 0.0;
  for (std::size_t u = 0; u < sites_.size(); ++u) {
    double e = 0.0;
    for (std::size_t c = 0; c < 3; ++c) {
      const double r = static_cast<double>(f[3 * u + c]) - measured[3 * u + c];
      e += r * r;
    }
    d2 += static_cast<double>(weights_[u]) * e;
  }
  return static_cast<float>(std::sqrt(d2));
}

void AccelReconstructor::prepare_sources(const std::int64_t* frames, std::size_t count,
                                         const float* measured, float* X,
                                         std::size_t stride) const {
  const bool central = stencil_ == AccelStencil::kCentral;
  if (central && measured == nullptr && count > 0)
    throw InvalidArgument("AccelReconstructor: the central stencil needs the source reading");
  const double dt = 1.0 / static_cast<double>(kin_.fps);
  const double fps2 = static_cast<double>(kin_.fps) * static_cast<double>(kin_.fps);
  const Vec3 g_dt2{0.0, kGravityY * dt * dt, 0.0};
  const std::size_t S = kin_.n_sites;
  for (std::size_t n = 0; n < count; ++n) {
    const std::int64_t i = frames[n];
    const auto a = static_cast<std::size_t>(source_predecessor(i));
    const auto b = static_cast<std::size_t>(i);
    const SourceState src = source_state(kin_, a, b, dt);
    const RotY rot_a(src.psi_a), unturn(-src.alpha);
    for (std::size_t u = 0; u < sites_.size(); ++u) {
      const std::size_t s = sites_[u];
      const Vec3 pa = src.root_a + rot_a(load3(kin_.site_positions + 3 * (a * S + s)));
      const Vec3 pb = src.root_b + load3(kin_.site_positions + 3 * (b * S + s));
      Vec3 w = pa - 2.0 * pb + src.d_b - g_dt2;
      if (central) {
        const Quat qb = load_quat(kin_.site_orientations + 4 * (b * S + s));
        w = w - (dt * dt) * rotate(qb, load3(measured + 3 * u));
      }
      const Vec3 x = (fps2 * sqrt_weights_[u]) * unturn(w);
      X[(3 * u + 0) * stride + n] = static_cast<float>(x.x);
      X[(3 * u + 1) * stride + n] = static_cast<float>(x.y);
      X[(3 * u + 2) * stride + n] = static_cast<float>(x.z);
    }
  }
}

void AccelReconstructor::prepare_targets(const std::int64_t* frames, std::size_t count,
                                         const float* measured, float* Y,
                                         std::size_t stride) const {
  const bool backward = stencil_ == AccelStencil::kBackward;
  if (backward && measured == nullptr && count > 0)
    throw InvalidArgument("AccelReconstructor: the backward stencil needs the target reading");
  const double dt = 1.0 / static_cast<double>(kin_.fps);
  const double h = 0.5 * dt;
  const double fps2 = static_cast<double>(kin_.fps) * static_cast<double>(kin_.fps);
  const std::size_t S = kin_.n_sites;
  for (std::size_t n = 0; n < count; ++n) {
    const std::int64_t j = frames[n];
    check_frame(j, "target");
    const auto c = static_cast<std::size_t>(j);
    const RotY turn(h * kin_.root_yaw_rate[c]);
    const Vec3 vc = h * horizontal(kin_.root_velocity + 3 * c);
    const Vec3 up{0.0, kin_.root_height[c], 0.0};
    for (std::size_t u = 0; u < sites_.size(); ++u) {
      const std::size_t s = sites_[u];
      Vec3 p = load3(kin_.site_positions + 3 * (c * S + s)) + vc;
      if (backward) {
        const Quat qc = load_quat(kin_.site_orientations + 4 * (c * S + s));
        p = p - (dt * dt) * rotate(qc, load3(measured + 3 * u));
      }
      const Vec3 y = (fps2 * sqrt_weights_[u]) * (turn(p) + up);
      Y[(3 * u + 0) * stride + n] = static_cast<float>(y.x);
      Y[(3 * u + 1) * stride + n] = static_cast<float>(y.y);
      Y[(3 * u + 2) * stride + n] = static_cast<float>(y.z);
    }
  }
}

namespace {

// The kernel is auto-vectorised for the baseline ISA; on x86-64 Linux with
// GCC it is also compiled for AVX2 (8 float lanes) and chosen at load time
// (target_clones / ifunc). AVX2 without FMA: the results are bit-identical.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && \
    !defined(SPARSEMOCAP_NO_TARGET_CLONES)
#define SMC_KERNEL_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define SMC_KERNEL_CLONES
#endif
#if defined(__GNUC__)
#define SMC_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define SMC_ALWAYS_INLINE inline
#endif

/// The k x k step with a compile-time number of components, so that the
/// component loop is unrolled and the target loop vectorises (float32 lanes,
/// branch-free select).
template <std::size_t C>
SMC_ALWAYS_INLINE void nearest_fixed(const float* __restrict X, std::size_t nx, std::size_t xs,
                                     const float* __restrict Y, std::size_t ny, std::size_t ys,
                                     float* __restrict best_d2,
                                     std::int32_t* __restrict best_source) {
  for (std::size_t n = 0; n < nx; ++n) {
    float x[C];
    for (std::size_t c = 0; c < C; ++c) x[c] = X[c * xs + n];
    const auto src = static_cast<std::int32_t>(n);
    for (std::size_t m = 0; m < ny; ++m) {
      float d = 0.0f;
#pragma GCC unroll 24
      for (std::size_t c = 0; c < C; ++c) {
        const float r = x[c] + Y[c * ys + m];
        d += r * r;
      }
      // Branch-free select; the integer one as a mask (GCC 12 if-converts
      // a float-conditioned integer ?: only in this form).
      const float cur = best_d2[m];
      const std::int32_t mask = -static_cast<std::int32_t>(d < cur);
      best_d2[m] = d < cur ? d : cur;
      best_source[m] = (src & mask) | (best_source[m] & ~mask);
    }
  }
}

/// Any number of components: accumulate over blocks of targets.
SMC_ALWAYS_INLINE void nearest_generic(const float* __restrict X, std::size_t nx, std::size_t xs,
                     const float* __restrict Y, std::size_t ny, std::size_t ys, std::size_t C,
                     float* __restrict best_d2, std::int32_t* __restrict best_source) {
  constexpr std::size_t kBlock = 64;
  float acc[kBlock];
  for (std::size_t m0 = 0; m0 < ny; m0 += kBlock) {
    const std::size_t len = std::min(kBlock, ny - m0);
    for (std::size_t n = 0; n < nx; ++n) {
      for (std::size_t m = 0; m < len; ++m) acc[m] = 0.0f;
      for (std::size_t c = 0; c < C; ++c) {
        const float x = X[c * xs + n];
        const float* y = Y + c * ys + m0;
        for (std::size_t m = 0; m < len; ++m) {
          const float r = x + y[m];
          acc[m] += r * r;
        }
      }
      const auto src = static_cast<std::int32_t>(n);
      for (std::size_t m = 0; m < len; ++m) {
        const float cur = best_d2[m0 + m];
        const std::int32_t mask = -static_cast<std::int32_t>(acc[m] < cur);
        best_d2[m0 + m] = acc[m] < cur ? acc[m] : cur;
        best_source[m0 + m] = (src & mask) | (best_source[m0 + m] & ~mask);
      }
    }
  }
}

SMC_KERNEL_CLONES
void nearest_dispatch(const float* X, std::size_t nx, std::size_t xs, const float* Y,
                      std::size_t ny, std::size_t ys, std::size_t C, float* best_d2,
                      std::int32_t* best_source) {
  switch (C) {
    case 3: return nearest_fixed<3>(X, nx, xs, Y, ny, ys, best_d2, best_source);
    case 6: return nearest_fixed<6>(X, nx, xs, Y, ny, ys, best_d2, best_source);
    case 9: return nearest_fixed<9>(X, nx, xs, Y, ny, ys, best_d2, best_source);
    case 12: return nearest_fixed<12>(X, nx, xs, Y, ny, ys, best_d2, best_source);
    case 15: return nearest_fixed<15>(X, nx, xs, Y, ny, ys, best_d2, best_source);
    case 18: return nearest_fixed<18>(X, nx, xs, Y, ny, ys, best_d2, best_source);
    case 21: return nearest_fixed<21>(X, nx, xs, Y, ny, ys, best_d2, best_source);
    default: return nearest_generic(X, nx, xs, Y, ny, ys, C, best_d2, best_source);
  }
}

}  // namespace

void AccelReconstructor::nearest_sources(const float* X, std::size_t nx, std::size_t x_stride,
                                         const float* Y, std::size_t ny, std::size_t y_stride,
                                         std::size_t n_components, float* best_d2,
                                         std::int32_t* best_source) {
  for (std::size_t m = 0; m < ny; ++m) {
    best_d2[m] = std::numeric_limits<float>::infinity();
    best_source[m] = -1;
  }
  if (nx == 0 || ny == 0) return;
  nearest_dispatch(X, nx, x_stride, Y, ny, y_stride, n_components, best_d2, best_source);
}

}  // namespace sparsemocap
