// Pose solver: analytic Jacobians against central differences, monotone
// Levenberg-Marquardt, the prior mean without control, the PCA variants, a
// synthetic truth off the candidate mean with accelerations simulated from
// the truth (the solver moves toward it), history handling and validation.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "sparsemocap/errors.hpp"
#include "sparsemocap/pose_solver.hpp"

namespace {

using sparsemocap::AccelStencil;
using sparsemocap::ControlSource;
using sparsemocap::InvalidArgument;
using sparsemocap::PoseKinematics;
using sparsemocap::PoseProblem;
using sparsemocap::PoseSolveInfo;
using sparsemocap::PoseSolver;
using sparsemocap::PoseSolverConfig;
using sparsemocap::RootMotion;
using sparsemocap::SiteDefinition;
using sparsemocap::SkeletonKinematics;
using sparsemocap::kin::Quat;
using sparsemocap::kin::Vec3;
namespace kin = sparsemocap::kin;

constexpr double kFps = 30.0;
constexpr double kDt = 1.0 / kFps;

/// A 15-node body: spine, two arms, two legs, end nodes; sensors on both
/// forearms and both shanks (mounted with non-trivial rotations).
SkeletonKinematics body() {
  const std::vector<std::int64_t> parents = {-1, 0, 1, 2, 3, 4, 2, 6, 7, 0, 9, 10, 0, 12, 13};
  const std::vector<double> offsets = {
      0, 0, 0,    0, 0.2, 0,   0, 0.3, 0,   0.2, 0, 0,    0.3, 0, 0,    0.25, 0, 0,  -0.2, 0, 0,  -0.3, 0, 0,
      -0.25, 0, 0, 0.1, 0, 0,  0, -0.45, 0, 0, -0.45, 0.02, -0.1, 0, 0, 0, -0.45, 0, 0, -0.45, 0.02};
  std::vector<SiteDefinition> sites(4);
  sites[0].joint = 4;
  sites[0].offset = {0.22, 0.01, 0.0};
  sites[1].joint = 7;
  sites[1].offset = {-0.22, 0.01, 0.0};
  sites[2].joint = 10;
  sites[2].offset = {0.0, -0.4, 0.03};
  sites[3].joint = 13;
  sites[3].offset = {0.0, -0.4, 0.03};
  sites[1].mount = kin::exp_map({0.0, 0.0, 1.2});
  sites[2].mount = kin::exp_map({0.4, -0.3, 0.2});
  return SkeletonKinematics(parents, offsets, sites);
}

constexpr std::size_t kJ = 15;

bool rotating(std::size_t j) { return j != 5 && j != 8 && j != 11 && j != 14; }

/// The "true" motion: every rotating joint swings about its own axis.
std::vector<Quat> truth_pose(double t) {
  std::vector<Quat> q(kJ);
  for (std::size_t j = 0; j < kJ; ++j) {
    if (!rotating(j)) continue;
    const double a = 0.25 + 0.05 * static_cast<double>(j % 4);
    const double w = 2.0 + 0.3 * static_cast<double>(j);
    const Vec3 axis{std::sin(1.0 + static_cast<double>(j)), std::cos(2.0 * static_cast<double>(j)), 0.5};
    const Vec3 dir = (1.0 / kin::norm(axis)) * axis;
    q[j] = kin::exp_map((j == 0 ? 0.3 : 1.0) * a * std::sin(w * t + 0.7 * static_cast<double>(j)) * dir +
                        Vec3{0.1, 0.0, 0.05});
  }
  return q;
}

RootMotion truth_root(double t) {
  RootMotion r;
  r.velocity = {0.1 * std::sin(t), 0.05 * std::cos(3 * t), 1.2 + 0.2 * std::sin(2 * t)};
  r.yaw_rate = 0.4 * std::cos(t);
  r.height = 1.0 + 0.03 * std::sin(6 * t);
  return r;
}

/// Independent reference of the readings: the root integrated in a world
/// frame with the trapezoid rule, sites by forward kinematics, the central
/// second difference centred on frame n.
struct TruthSequence {
  std::vector<std::vector<Quat>> poses;
  std::vector<RootMotion> roots;
  std::vector<std::vector<Vec3>> world;   // [frame][site]
  std::vector<std::vector<Quat>> sensor;  // [frame][site], sensor -> world
  std::vector<double> yaw;                 // [frame] heading angle

  TruthSequence(const SkeletonKinematics& sk, std::size_t frames) {
    double psi = 0.0;
    Vec3 root{0.0, 0.0, 0.0};
    for (std::size_t n = 0; n < frames; ++n) {
      const double t = static_cast<double>(n) * kDt;
      poses.push_back(truth_pose(t));
      roots.push_back(truth_root(t));
      if (n > 0) {
        const RootMotion& a = roots[n - 1];
        const RootMotion& b = roots[n];
        const double psi_b = psi + 0.5 * kDt * (a.yaw_rate + b.yaw_rate);
        const Vec3 va = kin::rotate(kin::exp_map({0, psi, 0}), {a.velocity.x, 0, a.velocity.z});
        const Vec3 vb = kin::rotate(kin::exp_map({0, psi_b, 0}), {b.velocity.x, 0, b.velocity.z});
        root = root + 0.5 * kDt * (va + vb);
        psi = psi_b;
      }
      yaw.push_back(psi);
      PoseKinematics k;
      sk.forward(poses.back().data(), k);
      const Quat qy = kin::exp_map({0, psi, 0});
      std::vector<Vec3> w;
      std::vector<Quat> r;
      for (std::size_t s = 0; s < sk.n_sites(); ++s) {
        w.push_back(Vec3{root.x, roots.back().height, root.z} + kin::rotate(qy, k.site_positions[s]));
        r.push_back(qy * k.site_orientations[s]);
      }
      world.push_back(w);
      sensor.push_back(r);
    }
  }

  /// p'' [S*3] of every site at frame n in the heading frame of n.
  std::vector<double> heading_acceleration(std::size_t n) const {
    std::vector<double> out;
    for (std::size_t s = 0; s < world[n].size(); ++s) {
      const Vec3 acc = (1.0 / (kDt * kDt)) * (world[n - 1][s] - 2.0 * world[n][s] + world[n + 1][s]);
      const Vec3 h = kin::rotate_inverse(kin::exp_map({0, yaw[n], 0}), acc);
      out.insert(out.end(), {h.x, h.y, h.z});
    }
    return out;
  }

  /// Specific force [S*3] at frame n (central difference, needs n-1, n+1).
  std::vector<double> reading(std::size_t n) const {
    std::vector<double> out;
    for (std::size_t s = 0; s < world[n].size(); ++s) {
      const Vec3 acc = (1.0 / (kDt * kDt)) * (world[n - 1][s] - 2.0 * world[n][s] + world[n + 1][s]);
      const Vec3 f = kin::rotate_inverse(sensor[n][s], acc - Vec3{0, -9.81, 0});
      out.insert(out.end(), {f.x, f.y, f.z});
    }
    return out;
  }
};

std::vector<double> flat(const std::vector<Quat>& q) {
  std::vector<double> out;
  for (const Quat& v : q) out.insert(out.end(), {v.x, v.y, v.z, v.w});
  return out;
}

/// K candidates around `centre`: centre_j exp(offset_j + noise).
std::vector<double> candidates_around(const std::vector<Quat>& centre, std::size_t k, double offset, double noise,
                                      unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<Vec3> off(kJ);
  for (std::size_t j = 0; j < kJ; ++j) off[j] = offset * Vec3{n01(rng), n01(rng), n01(rng)};
  std::vector<double> out;
  for (std::size_t c = 0; c < k; ++c)
    for (std::size_t j = 0; j < kJ; ++j) {
      Quat q = centre[j];
      if (rotating(j)) q = q * kin::exp_map(off[j] + noise * Vec3{n01(rng), n01(rng), n01(rng)});
      out.insert(out.end(), {q.x, q.y, q.z, q.w});
    }
  return out;
}

/// A solver that has seen frames 0 and 1 of the truth (its history holds
/// their poses, root motion and readings).
PoseSolver warmed_solver(const TruthSequence& truth, PoseSolverConfig cfg) {
  PoseSolver solver(body(), {0, 1, 2, 3}, {1.0, 0.5, 1.0, 2.0}, kFps, cfg);
  std::vector<double> out(4 * kJ);
  for (std::size_t n = 0; n < 2; ++n) {
    const std::vector<double> cand = flat(truth.poses[n]);
    const std::vector<double> s = truth.reading(std::max<std::size_t>(n, 1));
    solver.solve(cand.data(), nullptr, 1, nullptr, truth.roots[n], s.data(), out.data());
  }
  return solver;
}

double max_abs(const std::vector<double>& v) {
  double m = 0.0;
  for (double x : v) m = std::max(m, std::abs(x));
  return m;
}

struct Variant {
  AccelStencil stencil;
  int order;
  ControlSource source = ControlSource::kOutputSequence;
};

/// The defaults with the control term on the output sequence.
PoseSolverConfig sequence_config() {
  PoseSolverConfig c;
  c.control_source = ControlSource::kOutputSequence;
  return c;
}

class JacobianTest : public ::testing::TestWithParam<Variant> {};

TEST_P(JacobianTest, AnalyticMatchesCentralDifferences) {
  const TruthSequence truth(body(), 6);
  PoseSolverConfig cfg;
  cfg.stencil = GetParam().stencil;
  cfg.smooth_order = GetParam().order;
  cfg.control_source = GetParam().source;
  cfg.w_control = 0.01;
  cfg.w_smooth = 3.0;
  const PoseSolver solver = warmed_solver(truth, cfg);
  const std::vector<double> cand = candidates_around(truth.poses[2], 8, 0.1, 0.1, 11);
  const std::vector<double> prev = flat(truth.poses[0]);
  std::vector<double> previous = prev;
  const std::vector<double> p1 = flat(truth.poses[1]);
  previous.insert(previous.end(), p1.begin(), p1.end());
  const std::vector<double> s = truth.reading(2);
  std::vector<double> acc = truth.heading_acceleration(2);
  for (double& a : acc) a += 2.0;  // away from the truth: the orientation term has a gradient
  const PoseProblem pr =
      solver.prepare(cand.data(), nullptr, 8, previous.data(), truth.roots[2], s.data(), acc.data());
  ASSERT_TRUE(pr.control_active());
  ASSERT_TRUE(pr.smooth_active());
  const std::size_t n = pr.n_parameters(), m = pr.n_residuals();
  ASSERT_EQ(n, 3u * 11u);  // 11 rotating joints
  std::mt19937 rng(7);
  std::normal_distribution<double> n01(0.0, 0.2);
  for (int trial = 0; trial < 3; ++trial) {
    std::vector<double> x(n);
    for (double& v : x) v = n01(rng);
    std::vector<double> r(m), jac(m * n), rp(m), rm(m);
    pr.residuals(x.data(), r.data(), jac.data());
    const double h = 1e-6;
    std::vector<double> diff(m * n);
    for (std::size_t c = 0; c < n; ++c) {
      std::vector<double> xp = x, xm = x;
      xp[c] += h;
      xm[c] -= h;
      pr.residuals(xp.data(), rp.data(), nullptr);
      pr.residuals(xm.data(), rm.data(), nullptr);
      for (std::size_t i = 0; i < m; ++i) diff[i * n + c] = (rp[i] - rm[i]) / (2 * h) - jac[i * n + c];
    }
    EXPECT_GT(max_abs(jac), 0.1);
    EXPECT_LT(max_abs(diff), 1e-6 * max_abs(jac)) << "trial " << trial;
    // The energy is |r|^2 + prior.
    double rr = 0.0;
    for (double v : r) rr += v * v;
    const auto e = pr.energy(x.data());
    EXPECT_NEAR(e.control + e.smooth, rr, 1e-9 * rr);
  }
}

INSTANTIATE_TEST_SUITE_P(Variants, JacobianTest,
                         ::testing::Values(Variant{AccelStencil::kCentral, 1}, Variant{AccelStencil::kBackward, 1},
                                           Variant{AccelStencil::kCentral, 2}, Variant{AccelStencil::kBackward, 2},
                                           Variant{AccelStencil::kCentral, 1, ControlSource::kGiven}));

TEST(PoseSolver, EnergyDecreasesMonotonically) {
  const TruthSequence truth(body(), 6);
  for (AccelStencil st : {AccelStencil::kCentral, AccelStencil::kBackward}) {
    PoseSolverConfig cfg = sequence_config();
    cfg.stencil = st;
    cfg.w_control = 0.05;
    cfg.iterations = 25;
    cfg.tolerance = 0.0;
    PoseSolver solver = warmed_solver(truth, cfg);
    const std::vector<double> cand = candidates_around(truth.poses[2], 12, 0.15, 0.1, 3);
    const std::vector<double> s = truth.reading(2);
    std::vector<double> out(4 * kJ);
    const PoseSolveInfo info = solver.solve(cand.data(), nullptr, 12, nullptr, truth.roots[2], s.data(), out.data());
    ASSERT_TRUE(info.control_active);
    ASSERT_FALSE(info.energy_history.empty());
    EXPECT_EQ(info.energy_history.size(), info.iterations);
    double last = info.before.total();
    for (double e : info.energy_history) {
      EXPECT_LE(e, last);
      last = e;
    }
    EXPECT_DOUBLE_EQ(info.after.total(), info.energy_history.back());
    EXPECT_LT(info.after.total(), 0.5 * info.before.total());
    EXPECT_GE(info.accepted, 1u);
  }
}

TEST(PoseSolver, WithoutControlTheSolutionIsThePriorMean) {
  const TruthSequence truth(body(), 6);
  PoseSolverConfig cfg;
  cfg.w_control = 0.0;
  cfg.w_smooth = 0.0;
  PoseSolver solver = warmed_solver(truth, cfg);
  const std::vector<double> cand = candidates_around(truth.poses[2], 10, 0.2, 0.15, 9);
  std::vector<double> w(10);
  for (std::size_t k = 0; k < w.size(); ++k) w[k] = 1.0 + static_cast<double>(k);
  const std::vector<double> s = truth.reading(2);
  const PoseProblem pr = solver.prepare(cand.data(), w.data(), 10, nullptr, truth.roots[2], s.data());
  // The mean is the weighted Karcher mean: the weighted mean of the tangent
  // vectors vanishes.
  for (double c : pr.prior_centre()) EXPECT_NEAR(c, 0.0, 1e-6);
  std::vector<double> out(4 * kJ);
  const PoseSolveInfo info = solver.solve(cand.data(), w.data(), 10, nullptr, truth.roots[2], s.data(), out.data());
  EXPECT_NEAR(info.after.total(), 0.0, 1e-20);
  for (std::size_t j = 0; j < kJ; ++j) {
    const Quat q{out[4 * j], out[4 * j + 1], out[4 * j + 2], out[4 * j + 3]};
    EXPECT_LT(kin::angle_between(q, pr.mean_pose()[j]), 1e-6) << "node " << j;
  }
  // The same with default weights on the first frame of a stream (no
  // history: neither control nor smoothness).
  PoseSolver fresh(body(), {0, 1, 2, 3}, {}, kFps);
  const PoseSolveInfo first = fresh.solve(cand.data(), w.data(), 10, nullptr, truth.roots[2], s.data(), out.data());
  EXPECT_FALSE(first.control_active);
  EXPECT_FALSE(first.smooth_active);
  for (std::size_t j = 0; j < kJ; ++j) {
    const Quat q{out[4 * j], out[4 * j + 1], out[4 * j + 2], out[4 * j + 3]};
    EXPECT_LT(kin::angle_between(q, pr.mean_pose()[j]), 1e-6) << "node " << j;
  }
}

/// Distance of a pose to the truth: RMS over sites of the heading-frame
/// position error (m), and RMS over rotating joints of the angle (rad).
std::pair<double, double> pose_error(const SkeletonKinematics& sk, const std::vector<double>& pose,
                                     const std::vector<Quat>& truth) {
  PoseKinematics a, b;
  sk.forward(pose.data(), a);
  sk.forward(truth.data(), b);
  double sp = 0.0, ang = 0.0;
  for (std::size_t s = 0; s < sk.n_sites(); ++s) {
    const Vec3 d = a.site_positions[s] - b.site_positions[s];
    sp += kin::dot(d, d);
  }
  std::size_t nr = 0;
  for (std::size_t j = 0; j < kJ; ++j) {
    if (!rotating(j)) continue;
    const Quat q{pose[4 * j], pose[4 * j + 1], pose[4 * j + 2], pose[4 * j + 3]};
    const double e = kin::angle_between(q, truth[j]);
    ang += e * e;
    ++nr;
  }
  return {std::sqrt(sp / static_cast<double>(sk.n_sites())), std::sqrt(ang / static_cast<double>(nr))};
}

TEST(PoseSolver, MovesTowardTheTruth) {
  const SkeletonKinematics sk = body();
  const TruthSequence truth(sk, 6);
  PoseSolverConfig cfg = sequence_config();
  cfg.w_control = 1e-2;
  cfg.w_smooth = 0.0;
  cfg.prior_epsilon = 0.05;
  cfg.iterations = 10;
  PoseSolver solver = warmed_solver(truth, cfg);
  // Candidates: a common offset of ~0.2 rad per axis plus spread.
  const std::size_t k = 16;
  const std::vector<double> cand = candidates_around(truth.poses[2], k, 0.2, 0.12, 21);
  std::vector<double> previous = flat(truth.poses[0]);
  const std::vector<double> p1 = flat(truth.poses[1]);
  previous.insert(previous.end(), p1.begin(), p1.end());
  const std::vector<double> s = truth.reading(2);
  const PoseProblem pr = solver.prepare(cand.data(), nullptr, k, previous.data(), truth.roots[2], s.data());
  const std::vector<double> mean = flat(pr.mean_pose());
  // At the truth the control residual vanishes (the readings are its own).
  PoseProblem at_truth = solver.prepare(flat(truth.poses[2]).data(), nullptr, 1, previous.data(), truth.roots[2],
                                        s.data());
  std::vector<double> zero(at_truth.n_parameters(), 0.0);
  EXPECT_LT(at_truth.energy(zero.data()).control_distance, 1e-6);
  std::vector<double> out(4 * kJ);
  const PoseSolveInfo info =
      solver.solve(cand.data(), nullptr, k, previous.data(), truth.roots[2], s.data(), out.data());
  const auto before = pose_error(sk, mean, truth.poses[2]);
  const auto after = pose_error(sk, out, truth.poses[2]);
  EXPECT_GT(before.first, 0.05);
  EXPECT_LT(after.first, 0.3 * before.first) << "site error " << before.first << " -> " << after.first;
  EXPECT_LT(after.second, before.second) << "angle error " << before.second << " -> " << after.second;
  EXPECT_LT(info.after.control_distance, 0.2 * info.before.control_distance);
}

TEST(PoseSolver, ReadingsAndRootMotionComeFromTheHistory) {
  const TruthSequence truth(body(), 8);
  for (AccelStencil st : {AccelStencil::kCentral, AccelStencil::kBackward}) {
    PoseSolverConfig cfg = sequence_config();
    cfg.stencil = st;
    PoseSolver solver(body(), {0, 1, 2, 3}, {}, kFps, cfg);
    std::vector<double> out(4 * kJ);
    for (std::size_t n = 0; n < 5; ++n) {
      const std::vector<double> cand = flat(truth.poses[n]);
      const std::vector<double> s = truth.reading(std::max<std::size_t>(n, 1));
      const PoseSolveInfo info = solver.solve(cand.data(), nullptr, 1, nullptr, truth.roots[n], s.data(), out.data());
      EXPECT_EQ(info.control_active, n >= 2) << n;
      EXPECT_EQ(info.smooth_active, n >= 1) << n;
      EXPECT_EQ(solver.history_length(), std::min<std::size_t>(n + 1, 2));
    }
    solver.reset();
    EXPECT_EQ(solver.history_length(), 0u);
  }
  // Central stencil, truth in the history: the control residual at the truth
  // is zero only with the previous reading s^{t-1}, which the solver kept.
  PoseSolver solver(body(), {0, 1, 2, 3}, {}, kFps, sequence_config());
  std::vector<double> out(4 * kJ);
  for (std::size_t n = 1; n < 3; ++n) {
    const std::vector<double> cand = flat(truth.poses[n]);
    const std::vector<double> s = truth.reading(n);
    solver.solve(cand.data(), nullptr, 1, nullptr, truth.roots[n], s.data(), out.data());
  }
  std::vector<double> previous = flat(truth.poses[1]);
  const std::vector<double> p2 = flat(truth.poses[2]);
  previous.insert(previous.end(), p2.begin(), p2.end());
  std::vector<double> garbage(12, 3.0);  // s^t: not used by the central stencil
  const PoseProblem pr =
      solver.prepare(flat(truth.poses[3]).data(), nullptr, 1, previous.data(), truth.roots[3], garbage.data());
  std::vector<double> zero(pr.n_parameters(), 0.0);
  EXPECT_LT(pr.energy(zero.data()).control_distance, 1e-6);
  // A missing (NaN) sensor is left out of the control term.
  std::vector<double> s3 = truth.reading(3);
  PoseSolverConfig back = sequence_config();
  back.stencil = AccelStencil::kBackward;
  PoseSolver b(body(), {0, 1, 2, 3}, {}, kFps, back);
  for (std::size_t n = 1; n < 3; ++n) {
    const std::vector<double> s = truth.reading(n);
    b.solve(flat(truth.poses[n]).data(), nullptr, 1, nullptr, truth.roots[n], s.data(), out.data());
  }
  const PoseProblem full = b.prepare(flat(truth.poses[3]).data(), nullptr, 1, previous.data(), truth.roots[3], s3.data());
  s3[3] = std::nan("");
  const PoseProblem part = b.prepare(flat(truth.poses[3]).data(), nullptr, 1, previous.data(), truth.roots[3], s3.data());
  const double d_full = full.energy(zero.data()).control_distance;
  const double d_part = part.energy(zero.data()).control_distance;
  EXPECT_GT(d_full, d_part);
  EXPECT_TRUE(std::isfinite(d_part));
  std::vector<double> cand4 = candidates_around(truth.poses[3], 6, 0.05, 0.05, 1);
  const PoseSolveInfo info = b.solve(cand4.data(), nullptr, 6, previous.data(), truth.roots[3], s3.data(), out.data());
  for (double v : out) EXPECT_TRUE(std::isfinite(v));
  EXPECT_LE(info.after.total(), info.before.total());
}

TEST(PoseSolver, GivenAccelerationsAndRootAcceleration) {
  const SkeletonKinematics sk = body();
  const TruthSequence truth(sk, 8);
  std::vector<double> out(4 * kJ);
  // kGiven: with the true p'' the truth's control residual vanishes; it needs
  // no history, and without site accelerations the term is off.
  PoseSolver given(body(), {0, 1, 2, 3}, {}, kFps);
  ASSERT_EQ(given.config().control_source, ControlSource::kGiven);
  const std::vector<double> s3 = truth.reading(3), a3 = truth.heading_acceleration(3);
  const std::vector<double> t3 = flat(truth.poses[3]);
  const PoseProblem pg = given.prepare(t3.data(), nullptr, 1, nullptr, truth.roots[3], s3.data(), a3.data());
  ASSERT_TRUE(pg.control_active());
  std::vector<double> zero(pg.n_parameters(), 0.0);
  EXPECT_LT(pg.energy(zero.data()).control_distance, 1e-9);
  EXPECT_FALSE(given.prepare(t3.data(), nullptr, 1, nullptr, truth.roots[3], s3.data()).control_active());
  // Candidates off the truth: the given-acceleration term pulls the sensor
  // orientations toward the truth.
  PoseSolverConfig cfg;
  cfg.w_control = 0.1;
  cfg.iterations = 10;
  PoseSolver g2(body(), {0, 1, 2, 3}, {}, kFps, cfg);
  const std::vector<double> cand = candidates_around(truth.poses[3], 16, 0.15, 0.12, 5);
  const PoseSolveInfo info =
      g2.solve(cand.data(), nullptr, 16, nullptr, truth.roots[3], s3.data(), out.data(), a3.data());
  EXPECT_TRUE(info.control_active);
  EXPECT_LT(info.after.control_distance, 0.8 * info.before.control_distance);
  // The sensors' orientations move toward the truth's.
  const PoseProblem pc = g2.prepare(cand.data(), nullptr, 16, nullptr, truth.roots[3], s3.data(), a3.data());
  auto sensor_angle = [&](const std::vector<double>& pose) {
    PoseKinematics a, b;
    sk.forward(pose.data(), a);
    sk.forward(truth.poses[3].data(), b);
    double e = 0.0;
    for (std::size_t u = 0; u < 4; ++u) e += kin::angle_between(a.site_orientations[u], b.site_orientations[u]);
    return e / 4.0;
  };
  EXPECT_LT(sensor_angle(out), 0.8 * sensor_angle(flat(pc.mean_pose())));

  // Root acceleration: replacing the root's second difference by the true
  // root acceleration keeps the truth's residual at (numerically) zero.
  PoseSolver seq(body(), {0, 1, 2, 3}, {}, kFps, sequence_config());
  auto with_acc = [&](std::size_t n) {
    RootMotion r = truth.roots[n];
    r.has_acceleration = true;
    // Root acceleration in the heading frame of n: the world second
    // difference of the root (integrated as in TruthSequence).
    Vec3 root[3];
    double psi[3];
    for (int d = 0; d < 3; ++d) {
      const std::size_t m = n - 1 + static_cast<std::size_t>(d);
      psi[d] = truth.yaw[m];
      // site 0 minus its root-relative part gives the root position
      PoseKinematics k;
      sk.forward(truth.poses[m].data(), k);
      root[d] = truth.world[m][0] - kin::rotate(kin::exp_map({0, psi[d], 0}), k.site_positions[0]);
    }
    const Vec3 acc = (1.0 / (kDt * kDt)) * (root[0] - 2.0 * root[1] + root[2]);
    r.acceleration = kin::rotate_inverse(kin::exp_map({0, psi[1], 0}), acc);
    return r;
  };
  for (std::size_t n = 1; n < 3; ++n) {
    const std::vector<double> s = truth.reading(n);
    seq.solve(flat(truth.poses[n]).data(), nullptr, 1, nullptr, with_acc(n), s.data(), out.data());
  }
  std::vector<double> previous = flat(truth.poses[1]);
  const std::vector<double> p2 = flat(truth.poses[2]);
  previous.insert(previous.end(), p2.begin(), p2.end());
  const PoseProblem pr = seq.prepare(t3.data(), nullptr, 1, previous.data(), with_acc(3), s3.data());
  EXPECT_LT(pr.energy(zero.data()).control_distance, 1e-6);
  // The central stencil uses t-1's root acceleration (from the history):
  // frame t's does not matter; the backward one uses frame t's.
  RootMotion wrong = with_acc(3);
  wrong.acceleration = wrong.acceleration + Vec3{1.0, 0.0, 0.0};
  const PoseProblem pw = seq.prepare(t3.data(), nullptr, 1, previous.data(), wrong, s3.data());
  EXPECT_LT(pw.energy(zero.data()).control_distance, 1e-6);
  // Nor whether frame t's root motion carries one at all.
  RootMotion plain = truth.roots[3];
  const PoseProblem pp = seq.prepare(t3.data(), nullptr, 1, previous.data(), plain, s3.data());
  EXPECT_LT(pp.energy(zero.data()).control_distance, 1e-6);
}

TEST(PoseSolver, PcaTruncation) {
  const TruthSequence truth(body(), 6);
  const std::vector<double> cand = candidates_around(truth.poses[2], 6, 0.1, 0.2, 4);
  const std::vector<double> s = truth.reading(2);
  PoseSolverConfig all, eig, one;
  eig.pca_components = 5;  // K - 1: every component, by the eigendecomposition
  one.pca_components = 1;
  const PoseSolver sa(body(), {0, 1, 2, 3}, {}, kFps, all), se(body(), {0, 1, 2, 3}, {}, kFps, eig),
      s1(body(), {0, 1, 2, 3}, {}, kFps, one);
  const PoseProblem pa = sa.prepare(cand.data(), nullptr, 6, nullptr, truth.roots[2], s.data());
  const PoseProblem pe = se.prepare(cand.data(), nullptr, 6, nullptr, truth.roots[2], s.data());
  const PoseProblem p1 = s1.prepare(cand.data(), nullptr, 6, nullptr, truth.roots[2], s.data());
  EXPECT_EQ(pa.n_components(), 5u);
  EXPECT_EQ(pe.n_components(), 5u);
  EXPECT_EQ(p1.n_components(), 1u);
  const std::vector<double>& a = pa.prior_matrix();
  const std::vector<double>& e = pe.prior_matrix();
  ASSERT_EQ(a.size(), e.size());
  double diff = 0.0, diff1 = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    diff = std::max(diff, std::abs(a[i] - e[i]));
    diff1 = std::max(diff1, std::abs(a[i] - p1.prior_matrix()[i]));
  }
  EXPECT_LT(diff, 1e-8 * max_abs(a));
  EXPECT_GT(diff1, 1e-3 * max_abs(a));
  // P (C + eps I) = I: the Mahalanobis distance of a candidate is finite and
  // the precision is symmetric positive definite along the candidates.
  const std::size_t n = pa.n_parameters();
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < i; ++j) EXPECT_NEAR(a[i * n + j], a[j * n + i], 1e-9 * max_abs(a));
}

TEST(PoseSolver, Validation) {
  const TruthSequence truth(body(), 4);
  EXPECT_THROW(PoseSolver(body(), {}, {}, kFps), InvalidArgument);
  EXPECT_THROW(PoseSolver(body(), {0, 4}, {}, kFps), InvalidArgument);
  EXPECT_THROW(PoseSolver(body(), {0, 0}, {}, kFps), InvalidArgument);
  EXPECT_THROW(PoseSolver(body(), {0, 1}, {1.0}, kFps), InvalidArgument);
  EXPECT_THROW(PoseSolver(body(), {0, 1}, {1.0, -1.0}, kFps), InvalidArgument);
  EXPECT_THROW(PoseSolver(body(), {0, 1}, {}, 0.0), InvalidArgument);
  auto bad = [](auto edit) {
    PoseSolverConfig c;
    edit(c);
    return c;
  };
  EXPECT_THROW(PoseSolver(body(), {0}, {}, kFps, bad([](PoseSolverConfig& c) { c.w_control = -1; })), InvalidArgument);
  EXPECT_THROW(PoseSolver(body(), {0}, {}, kFps, bad([](PoseSolverConfig& c) { c.w_prior = NAN; })), InvalidArgument);
  EXPECT_THROW(PoseSolver(body(), {0}, {}, kFps, bad([](PoseSolverConfig& c) { c.damping = 0; })), InvalidArgument);
  EXPECT_THROW(PoseSolver(body(), {0}, {}, kFps, bad([](PoseSolverConfig& c) { c.prior_epsilon = 0; })),
               InvalidArgument);
  EXPECT_THROW(PoseSolver(body(), {0}, {}, kFps, bad([](PoseSolverConfig& c) { c.smooth_order = 3; })),
               InvalidArgument);
  EXPECT_THROW(PoseSolver(body(), {0}, {}, kFps, bad([](PoseSolverConfig& c) { c.tolerance = -1; })),
               InvalidArgument);
  PoseSolver solver(body(), {0, 1, 2, 3}, {}, kFps);
  std::vector<double> cand = flat(truth.poses[1]);
  const std::vector<double> s = truth.reading(1);
  std::vector<double> out(4 * kJ);
  const RootMotion root = truth.roots[1];
  EXPECT_THROW(solver.solve(cand.data(), nullptr, 0, nullptr, root, s.data(), out.data()), InvalidArgument);
  EXPECT_THROW(solver.solve(nullptr, nullptr, 1, nullptr, root, s.data(), out.data()), InvalidArgument);
  const double negative = -1.0, zero_w = 0.0;
  EXPECT_THROW(solver.solve(cand.data(), &negative, 1, nullptr, root, s.data(), out.data()), InvalidArgument);
  EXPECT_THROW(solver.solve(cand.data(), &zero_w, 1, nullptr, root, s.data(), out.data()), InvalidArgument);
  RootMotion bad_root = root;
  bad_root.height = INFINITY;
  EXPECT_THROW(solver.solve(cand.data(), nullptr, 1, nullptr, bad_root, s.data(), out.data()), InvalidArgument);
  cand[5] = NAN;
  EXPECT_THROW(solver.solve(cand.data(), nullptr, 1, nullptr, root, s.data(), out.data()), InvalidArgument);
  EXPECT_EQ(solver.history_length(), 0u);  // failed solves leave no trace
}

}  // namespace
