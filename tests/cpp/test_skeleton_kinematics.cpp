// Skeleton forward kinematics against hand computations, the SO(3) helpers
// (exp / log maps, right Jacobians) against finite differences, and
// validation.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "sparsemocap/errors.hpp"
#include "sparsemocap/skeleton_kinematics.hpp"

namespace {

using sparsemocap::InvalidArgument;
using sparsemocap::PoseKinematics;
using sparsemocap::SiteDefinition;
using sparsemocap::SkeletonKinematics;
using sparsemocap::kin::Quat;
using sparsemocap::kin::Vec3;
namespace kin = sparsemocap::kin;

constexpr double kPi = 3.14159265358979323846;

Quat axis_angle(Vec3 axis, double angle) {
  const double n = kin::norm(axis);
  return kin::exp_map((angle / n) * axis);
}

void expect_vec(Vec3 a, Vec3 b, double tol = 1e-12) {
  EXPECT_NEAR(a.x, b.x, tol);
  EXPECT_NEAR(a.y, b.y, tol);
  EXPECT_NEAR(a.z, b.z, tol);
}

/// root -> a (offset +X 1) -> b (offset +Y 2); a site on b at (0, 0, 1).
SkeletonKinematics chain() {
  SiteDefinition site;
  site.joint = 2;
  site.offset = {0.0, 0.0, 1.0};
  return SkeletonKinematics({-1, 0, 1}, {0, 0, 0, 1, 0, 0, 0, 2, 0}, {site});
}

TEST(SkeletonKinematics, ChainByHand) {
  const SkeletonKinematics sk = chain();
  // Root 90 deg about Z (x -> y), a 90 deg about X (y -> z), b identity.
  const std::vector<Quat> q = {axis_angle({0, 0, 1}, kPi / 2), axis_angle({1, 0, 0}, kPi / 2), Quat{}};
  PoseKinematics k;
  sk.forward(q.data(), k);
  expect_vec(k.positions[0], {0, 0, 0});
  expect_vec(k.positions[1], {0, 1, 0});  // Rz (1, 0, 0)
  expect_vec(k.positions[2], {0, 1, 2});  // + Rz Rx (0, 2, 0) = + Rz (0, 0, 2)
  // Site: p_b + G_b (0, 0, 1) = (0, 1, 2) + Rz Rx (0, 0, 1) = + Rz (0, -1, 0) = + (1, 0, 0)
  expect_vec(k.site_positions[0], {1, 1, 2});
  // Sensor x axis: Rz Rx (1, 0, 0) = (0, 1, 0); sensor y axis: Rz (0, 0, 1) = (0, 0, 1).
  expect_vec(kin::rotate(k.site_orientations[0], {1, 0, 0}), {0, 1, 0});
  expect_vec(kin::rotate(k.site_orientations[0], {0, 1, 0}), {0, 0, 1});
  // Global orientation of b equals that of a (identity local rotation).
  EXPECT_NEAR(std::abs(kin::dot(k.orientations[2], k.orientations[1])), 1.0, 1e-12);
}

TEST(SkeletonKinematics, MountAndDoubleInputAndNormalisation) {
  SiteDefinition site;
  site.joint = 1;
  site.offset = {0.5, 0.0, 0.0};
  site.mount = {0.0, 0.0, 2.0, 2.0};  // 90 deg about Z, not normalised
  const SkeletonKinematics sk({-1, 0}, {0, 0, 0, 0, 1, 0}, {site});
  EXPECT_NEAR(kin::norm({sk.sites()[0].mount.x, sk.sites()[0].mount.z, sk.sites()[0].mount.w}), 1.0, 1e-12);
  // Root 90 deg about Y given unnormalised (x z -> -z x), child 180 deg about Z.
  const Quat ry = axis_angle({0, 1, 0}, kPi / 2), rz = axis_angle({0, 0, 1}, kPi);
  const std::vector<double> q = {3 * ry.x, 3 * ry.y, 3 * ry.z, 3 * ry.w, rz.x, rz.y, rz.z, rz.w};
  PoseKinematics k;
  sk.forward(q.data(), k);
  expect_vec(k.positions[1], {0, 1, 0});
  // G_1 = Ry Rz; site = (0,1,0) + Ry (Rz (0.5,0,0)) = (0,1,0) + Ry (-0.5,0,0) = (0,1,0) + (0,0,0.5)
  expect_vec(k.site_positions[0], {0, 1, 0.5});
  // Sensor x axis = G_1 mount (1,0,0) = Ry Rz (0,1,0) = Ry (0,-1,0) = (0,-1,0).
  expect_vec(kin::rotate(k.site_orientations[0], {1, 0, 0}), {0, -1, 0});
}

TEST(SkeletonKinematics, Topology) {
  const SkeletonKinematics sk({-1, 0, 1, 0, 3}, std::vector<double>(15, 0.1));
  EXPECT_EQ(sk.n_nodes(), 5u);
  EXPECT_EQ(sk.n_children(0), 2u);
  EXPECT_EQ(sk.n_children(2), 0u);
  EXPECT_TRUE(sk.is_ancestor_or_self(0, 4));
  EXPECT_TRUE(sk.is_ancestor_or_self(3, 4));
  EXPECT_TRUE(sk.is_ancestor_or_self(4, 4));
  EXPECT_FALSE(sk.is_ancestor_or_self(1, 4));
  EXPECT_FALSE(sk.is_ancestor_or_self(4, 3));
  EXPECT_EQ(sk.chain_to_root(4), (std::vector<std::size_t>{4, 3, 0}));
}

TEST(SkeletonKinematics, Validation) {
  EXPECT_THROW(SkeletonKinematics({}, {}), InvalidArgument);
  EXPECT_THROW(SkeletonKinematics({0}, {0, 0, 0}), InvalidArgument);
  EXPECT_THROW(SkeletonKinematics({-1, 1}, std::vector<double>(6, 0.0)), InvalidArgument);
  EXPECT_THROW(SkeletonKinematics({-1, 0}, std::vector<double>(5, 0.0)), InvalidArgument);
  std::vector<double> bad(6, 0.0);
  bad[4] = std::nan("");
  EXPECT_THROW(SkeletonKinematics({-1, 0}, bad), InvalidArgument);
  SiteDefinition s;
  s.joint = 2;
  EXPECT_THROW(SkeletonKinematics({-1, 0}, std::vector<double>(6, 0.0), {s}), InvalidArgument);
  s.joint = 1;
  s.mount = {0, 0, 0, 0};
  EXPECT_THROW(SkeletonKinematics({-1, 0}, std::vector<double>(6, 0.0), {s}), InvalidArgument);
  s.mount = {};
  s.offset = {0, INFINITY, 0};
  EXPECT_THROW(SkeletonKinematics({-1, 0}, std::vector<double>(6, 0.0), {s}), InvalidArgument);
}

TEST(Rotations, ExpLogRoundTrip) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 200; ++i) {
    Vec3 v{u(rng), u(rng), u(rng)};
    const double scale = i < 50 ? 1e-7 : (i < 100 ? 1e-3 : 2.5 / std::max(kin::norm(v), 1e-9) * std::abs(u(rng)));
    v = scale * v;
    const Quat q = kin::exp_map(v);
    EXPECT_NEAR(kin::dot(q, q), 1.0, 1e-14);
    expect_vec(kin::log_map(q), v, 1e-12);
    expect_vec(kin::log_map({-q.x, -q.y, -q.z, -q.w}), v, 1e-12);  // -q is the same rotation
  }
  // Rotating by exp(v) agrees with Rodrigues' formula.
  const Vec3 v{0.3, -0.8, 0.5}, p{1.0, 2.0, -0.5};
  const double t = kin::norm(v);
  const Vec3 k = (1.0 / t) * v;
  const Vec3 rod = std::cos(t) * p + std::sin(t) * kin::cross(k, p) + (1.0 - std::cos(t)) * kin::dot(k, p) * k;
  expect_vec(kin::rotate(kin::exp_map(v), p), rod, 1e-12);
  expect_vec(kin::rotate_inverse(kin::exp_map(v), rod), p, 1e-12);
  EXPECT_NEAR(kin::angle_between(kin::exp_map({0, 0, 0.2}), kin::exp_map({0, 0, -0.3})), 0.5, 1e-12);
}

TEST(Rotations, RightJacobiansMatchFiniteDifferences) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double h = 1e-6;
  for (int i = 0; i < 40; ++i) {
    const double scale = i < 10 ? 1e-5 : 2.0;
    const Vec3 v = scale * Vec3{u(rng), u(rng), u(rng)};
    const kin::Mat3 jr = kin::right_jacobian(v), jri = kin::right_jacobian_inverse(v);
    for (int c = 0; c < 3; ++c) {
      const Vec3 e{c == 0 ? h : 0.0, c == 1 ? h : 0.0, c == 2 ? h : 0.0};
      // exp(v + d) = exp(v) exp(J_r d): column c of J_r = log(exp(v)^-1 exp(v + e)) / h
      const Vec3 col = (0.5 / h) * (kin::log_map(kin::conjugate(kin::exp_map(v)) * kin::exp_map(v + e)) -
                                    kin::log_map(kin::conjugate(kin::exp_map(v)) * kin::exp_map(v - e)));
      expect_vec(col, {jr(0, c), jr(1, c), jr(2, c)}, 1e-8);
      // log(exp(v) exp(d)) = v + J_r^-1 d
      const Vec3 coli = (0.5 / h) * (kin::log_map(kin::exp_map(v) * kin::exp_map(e)) -
                                     kin::log_map(kin::exp_map(v) * kin::exp_map(-e)));
      expect_vec(coli, {jri(0, c), jri(1, c), jri(2, c)}, 1e-8);
    }
    const kin::Mat3 id = jr * jri;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(id(r, c), r == c ? 1.0 : 0.0, 1e-12);
  }
}

}  // namespace
