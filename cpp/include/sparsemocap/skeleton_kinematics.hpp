// A small C++ skeleton with forward kinematics of one pose, in double
// precision: the kinematic core of the pose solver (pose_solver.hpp).
//
// Conventions (those of the Python package, sparsemocap/skeleton.py and
// virtual_sensors.py):
//   * Nodes are topologically ordered: node 0 is the root (parent -1), every
//     other node's parent has a smaller index.
//   * offsets[j] is the rest offset of node j from its parent, metres, in the
//     parent's local frame (the root's offset is ignored).
//   * Local rotations are unit quaternions, x-first (x y z w).
//   * Forward kinematics of one pose, root at the origin:
//       G_0 = q_0,               p_0 = 0
//       G_j = G_parent q_j,      p_j = p_parent + G_parent offset_j
//   * A sensor site is a node plus an offset in the node's frame and a mount
//     rotation (sensor -> node):
//       p_site = p_joint + G_joint offset,   R_site = G_joint mount.
// When the root rotation is the root's rotation in the heading frame (as the
// database stores it, and as the reconstructor hands candidate poses over),
// p_j and p_site are positions relative to the root in the heading frame and
// G_j, R_site orientations relative to the heading frame: exactly the
// database's joint_positions, site_positions and site_orientations.
//
// The kin:: helpers are the rotation algebra the solver needs (exp / log
// maps of SO(3) on quaternions, the right Jacobian and its inverse); they
// are header-only and inline.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace sparsemocap {

namespace kin {

struct Vec3 {
  double x = 0.0, y = 0.0, z = 0.0;
};

/// Unit quaternion, x-first; identity by default.
struct Quat {
  double x = 0.0, y = 0.0, z = 0.0, w = 1.0;
};

inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator-(Vec3 a) { return {-a.x, -a.y, -a.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline double norm(Vec3 a) { return std::sqrt(dot(a, a)); }
inline Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}

/// Hamilton product a b (apply b first, then a).
inline Quat operator*(const Quat& a, const Quat& b) {
  return {a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
          a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
          a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
          a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z};
}
inline Quat conjugate(const Quat& q) { return {-q.x, -q.y, -q.z, q.w}; }
inline double dot(const Quat& a, const Quat& b) {
  return a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w;
}

/// q / |q|; the identity for a zero or non-finite quaternion.
inline Quat normalised(const Quat& q) {
  const double n = std::sqrt(dot(q, q));
  if (!(n > 0.0) || !std::isfinite(n)) return {};
  return {q.x / n, q.y / n, q.z / n, q.w / n};
}

/// q v q*: rotate v by the unit quaternion q.
inline Vec3 rotate(const Quat& q, Vec3 v) {
  const Vec3 u{q.x, q.y, q.z};
  const Vec3 t = 2.0 * cross(u, v);
  return v + q.w * t + cross(u, t);
}
/// q* v q: rotate v by the inverse of q.
inline Vec3 rotate_inverse(const Quat& q, Vec3 v) { return rotate(conjugate(q), v); }

/// exp map: the unit quaternion of the rotation vector v (axis * angle, rad).
inline Quat exp_map(Vec3 v) {
  const double theta = norm(v);
  const double half = 0.5 * theta;
  // sin(theta/2)/theta, with its series below 1e-4 rad (error < 1e-18).
  const double s = theta < 1e-4 ? 0.5 - theta * theta / 48.0 : std::sin(half) / theta;
  return {s * v.x, s * v.y, s * v.z, std::cos(half)};
}

/// log map: the rotation vector of q, angle in [0, pi] (q and -q give the same).
inline Vec3 log_map(const Quat& q_in) {
  Quat q = q_in;
  if (q.w < 0.0) q = {-q.x, -q.y, -q.z, -q.w};
  const Vec3 u{q.x, q.y, q.z};
  const double s = norm(u);
  if (s < 1e-8) {
    // theta = 2 atan2(s, w) ~ 2 s / w (1 - s^2 / (3 w^2)); error below 1e-24.
    const double f = 2.0 / q.w;
    return f * u;
  }
  const double theta = 2.0 * std::atan2(s, q.w);
  return (theta / s) * u;
}

/// Geodesic angle between two rotations, rad in [0, pi].
inline double angle_between(const Quat& a, const Quat& b) { return norm(log_map(conjugate(a) * b)); }

/// Row-major 3x3 matrix.
struct Mat3 {
  double m[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  double operator()(int r, int c) const { return m[3 * r + c]; }
  double& operator()(int r, int c) { return m[3 * r + c]; }
};

inline Mat3 operator*(const Mat3& a, const Mat3& b) {
  Mat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = a(i, 0) * b(0, j) + a(i, 1) * b(1, j) + a(i, 2) * b(2, j);
  return r;
}
inline Vec3 operator*(const Mat3& a, Vec3 v) {
  return {a(0, 0) * v.x + a(0, 1) * v.y + a(0, 2) * v.z, a(1, 0) * v.x + a(1, 1) * v.y + a(1, 2) * v.z,
          a(2, 0) * v.x + a(2, 1) * v.y + a(2, 2) * v.z};
}

/// I + a [v]x + b [v]x^2.
inline Mat3 skew_poly(Vec3 v, double a, double b) {
  const double xx = v.x * v.x, yy = v.y * v.y, zz = v.z * v.z;
  const double xy = v.x * v.y, xz = v.x * v.z, yz = v.y * v.z;
  Mat3 r;
  r.m[0] = 1.0 + b * (-yy - zz);
  r.m[1] = -a * v.z + b * xy;
  r.m[2] = a * v.y + b * xz;
  r.m[3] = a * v.z + b * xy;
  r.m[4] = 1.0 + b * (-xx - zz);
  r.m[5] = -a * v.x + b * yz;
  r.m[6] = -a * v.y + b * xz;
  r.m[7] = a * v.x + b * yz;
  r.m[8] = 1.0 + b * (-xx - yy);
  return r;
}

/// Right Jacobian of SO(3): exp(v + d) ~ exp(v) exp(J_r(v) d).
///   J_r(v) = I - (1 - cos t)/t^2 [v]x + (t - sin t)/t^3 [v]x^2,  t = |v|.
inline Mat3 right_jacobian(Vec3 v) {
  const double t2 = dot(v, v), t = std::sqrt(t2);
  if (t < 1e-4) return skew_poly(v, -0.5 + t2 / 24.0, 1.0 / 6.0 - t2 / 120.0);
  return skew_poly(v, -(1.0 - std::cos(t)) / t2, (t - std::sin(t)) / (t2 * t));
}

/// Inverse right Jacobian: log(exp(v) exp(d)) ~ v + J_r^-1(v) d.
///   J_r^-1(v) = I + 1/2 [v]x + (1/t^2 - (1 + cos t) / (2 t sin t)) [v]x^2.
inline Mat3 right_jacobian_inverse(Vec3 v) {
  const double t2 = dot(v, v), t = std::sqrt(t2);
  if (t < 1e-4) return skew_poly(v, 0.5, 1.0 / 12.0 + t2 / 720.0);
  return skew_poly(v, 0.5, 1.0 / t2 - (1.0 + std::cos(t)) / (2.0 * t * std::sin(t)));
}

}  // namespace kin

/// A sensor rigidly attached to a node: offset in the node's frame (m) and
/// mount rotation (sensor -> node).
struct SiteDefinition {
  std::size_t joint = 0;
  kin::Vec3 offset{};
  kin::Quat mount{};
};

/// Forward kinematics of one pose (see the file comment).
struct PoseKinematics {
  std::vector<kin::Vec3> positions;          ///< [J] node positions, root at the origin
  std::vector<kin::Quat> orientations;       ///< [J] global node orientations G_j
  std::vector<kin::Vec3> site_positions;     ///< [S] p_joint + G_joint offset
  std::vector<kin::Quat> site_orientations;  ///< [S] G_joint mount (sensor -> frame of the root's parent)
};

/// Skeleton topology, rest offsets and sensor sites; immutable, thread-safe.
class SkeletonKinematics {
 public:
  /// `parents` [J] (-1 for node 0, else a smaller index), `offsets` [J*3]
  /// metres (finite), `sites` (joint < J, finite offset, non-zero mount;
  /// mounts are normalised). Throws InvalidArgument otherwise.
  SkeletonKinematics(std::vector<std::int64_t> parents, std::vector<double> offsets,
                     std::vector<SiteDefinition> sites = {});

  std::size_t n_nodes() const noexcept { return parents_.size(); }
  std::size_t n_sites() const noexcept { return sites_.size(); }
  const std::vector<std::int64_t>& parents() const noexcept { return parents_; }
  kin::Vec3 offset(std::size_t j) const { return offsets_[j]; }
  const std::vector<SiteDefinition>& sites() const noexcept { return sites_; }
  /// Number of direct children of node j.
  std::size_t n_children(std::size_t j) const { return n_children_[j]; }
  /// True when `a` is j or one of j's ancestors.
  bool is_ancestor_or_self(std::size_t a, std::size_t j) const;
  /// The chain j, parent(j), ..., 0.
  std::vector<std::size_t> chain_to_root(std::size_t j) const;

  /// Forward kinematics of one pose of local rotations [J] (normalised on
  /// the way; a zero quaternion counts as the identity). Fills every field
  /// of `out` (resized as needed; reuse `out` to avoid allocations).
  void forward(const kin::Quat* rotations, PoseKinematics& out) const;
  /// The same from x-first doubles [J*4].
  void forward(const double* rotations, PoseKinematics& out) const;

 private:
  std::vector<std::int64_t> parents_;
  std::vector<kin::Vec3> offsets_;
  std::vector<SiteDefinition> sites_;
  std::vector<std::size_t> n_children_;
};

}  // namespace sparsemocap
