// Internal geometry helpers of the library, on the one set of vector and
// quaternion types (kin:: of skeleton_kinematics.hpp): rotations about +Y
// (the heading), quaternion arrays (x y z w) and their blending / filtering.
// Not installed.
#pragma once

#include <cmath>
#include <cstddef>

#include "sparsemocap/skeleton_kinematics.hpp"

namespace sparsemocap::geometry {

using kin::Quat;
using kin::Vec3;

/// The rotation by `angle` (rad) about +Y.
inline Quat yaw_quat(double angle) { return {0.0, std::sin(0.5 * angle), 0.0, std::cos(0.5 * angle)}; }

/// R_y(angle) v.
inline Vec3 yaw_rotate(double angle, Vec3 v) {
  const double c = std::cos(angle), s = std::sin(angle);
  return {c * v.x + s * v.z, v.y, -s * v.x + c * v.z};
}

inline Quat load_quat(const double* q) { return {q[0], q[1], q[2], q[3]}; }
inline Quat load_quat(const float* q) { return {q[0], q[1], q[2], q[3]}; }
inline void store_quat(const Quat& q, double* out) {
  out[0] = q.x, out[1] = q.y, out[2] = q.z, out[3] = q.w;
}

/// One step of the exponential quaternion filter, per quaternion of
/// `state` [n*4] (in/out): state = normalise((1 - alpha) state + alpha s q),
/// s = +-1 so that q lies in the state's hemisphere.
inline void exponential_step(double* state, const double* q, std::size_t n, double alpha) {
  for (std::size_t i = 0; i < n; ++i) {
    double* p = state + 4 * i;
    const double* c = q + 4 * i;
    const double d = p[0] * c[0] + p[1] * c[1] + p[2] * c[2] + p[3] * c[3];
    const double s = d < 0.0 ? -1.0 : 1.0;
    double m[4];
    for (int k = 0; k < 4; ++k) m[k] = (1.0 - alpha) * p[k] + alpha * s * c[k];
    const double norm = std::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2] + m[3] * m[3]);
    for (int k = 0; k < 4; ++k) p[k] = m[k] / norm;
  }
}

/// Normalise each of n quaternions [n*4] in place.
inline void normalise_quats(double* q, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) {
    double* p = q + 4 * i;
    const double norm = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2] + p[3] * p[3]);
    for (int k = 0; k < 4; ++k) p[k] /= norm;
  }
}

}  // namespace sparsemocap::geometry
