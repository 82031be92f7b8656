// sparsemocap::Reconstructor on a small synthetic motion (a MotionView over
// in-memory arrays): config validation, replay of a clip, the gap rules,
// concurrent-use detection. Its equality with the Python pipeline it
// replaced is tested on real data in tests/python/test_reconstructor_parity.py.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <thread>
#include <vector>

#include "sparsemocap/errors.hpp"
#include "sparsemocap/feature_filter.hpp"
#include "sparsemocap/reconstructor.hpp"

namespace sparsemocap {
namespace {

/// Two clips of 40 frames; a root and one child; sites "pelvis" (root, no
/// offset) and "lwrist", "rwrist" (child). Every frame's readings differ.
struct Synthetic {
  static constexpr std::size_t kN = 80, kS = 3, kJ = 2;
  std::vector<float> acc, free_acc, site_pos, site_ori, vel, height, yaw, rot, joints;
  std::vector<std::int32_t> clips;
  MotionView view;

  Synthetic() {
    for (std::size_t r = 0; r < kN; ++r) {
      const double t = static_cast<double>(r);
      clips.push_back(r < kN / 2 ? 0 : 1);
      for (std::size_t s = 0; s < kS; ++s)
        for (int c = 0; c < 3; ++c) {
          const double phase = 0.37 * t + 1.3 * static_cast<double>(s) + 0.7 * c + (r < kN / 2 ? 0.0 : 0.5);
          acc.push_back(static_cast<float>(3.0 * std::sin(phase) + (c == 1 ? 9.81 : 0.0)));
          free_acc.push_back(static_cast<float>(std::cos(phase)));
          site_pos.push_back(static_cast<float>(0.1 * static_cast<double>(s) + 0.01 * c));
        }
      const double a = 0.02 * t;  // root turns about +Y, child about +X
      const float root_q[4] = {0.0f, static_cast<float>(std::sin(a / 2)), 0.0f, static_cast<float>(std::cos(a / 2))};
      const float child_q[4] = {static_cast<float>(std::sin(a)), 0.0f, 0.0f, static_cast<float>(std::cos(a))};
      for (std::size_t s = 0; s < kS; ++s) site_ori.insert(site_ori.end(), root_q, root_q + 4);
      rot.insert(rot.end(), root_q, root_q + 4);
      rot.insert(rot.end(), child_q, child_q + 4);
      vel.insert(vel.end(), {0.5f, 0.0f, 0.0f});
      height.push_back(1.0f);
      yaw.push_back(0.1f);
      joints.insert(joints.end(), {0.0f, 0.0f, 0.0f, 0.0f, 0.5f, static_cast<float>(0.01 * t)});
    }
    view.path = "synthetic";
    view.fps = 30.0;
    view.n_frames = kN;
    view.node_names = {"root", "child"};
    view.node_parents = {-1, 0};
    view.node_offsets = {0, 0, 0, 0, 0.5, 0};
    view.sites = {SiteInfo{"pelvis", "root", {0, 0, 0}, {0, 0, 0, 1}},
                  SiteInfo{"lwrist", "child", {0, 0.2, 0}, {0, 0, 0, 1}},
                  SiteInfo{"rwrist", "child", {0, 0.3, 0}, {0, 0, 0, 1}}};
    view.accelerations = acc.data();
    view.free_accelerations = free_acc.data();
    view.site_positions = site_pos.data();
    view.site_orientations = site_ori.data();
    view.root_velocity = vel.data();
    view.root_height = height.data();
    view.root_yaw_rate = yaw.data();
    view.rotations = rot.data();
    view.joint_positions = joints.data();
    view.clip_index = clips.data();
  }

  /// The readings of `sensors` (site indices) at row r.
  std::vector<double> reading(std::size_t r, const std::vector<std::size_t>& sites) const {
    std::vector<double> out;
    for (std::size_t s : sites)
      for (int c = 0; c < 3; ++c) out.push_back(acc[(r * kS + s) * 3 + static_cast<std::size_t>(c)]);
    return out;
  }
};

ReconstructorConfig small_config() {
  ReconstructorConfig c;
  c.sensors = {"lwrist", "rwrist"};
  c.k = 8;
  c.blend = 1;
  c.smoothing = Smoothing::kNone;
  return c;
}

/// small_config() with 8 paths for the local correction, no distance limit
/// and the plain correction (the newest node, no low-pass, every block):
/// the defaults have the lags, the low-pass and the readings block on.
ReconstructorConfig correction_config() {
  ReconstructorConfig c = small_config();
  c.k = 16;
  c.blend = c.graph.n_paths = 8;
  c.local_regression_paths = 8;
  c.local_regression_max_distance = 0.0;
  c.local_regression_lags = 1;
  c.local_regression_smoothing = 1.0;
  c.local_regression_readings_block = false;
  return c;
}

std::string message_of(const ReconstructorConfig& c) {
  try {
    c.validate();
  } catch (const ReconstructionError& e) {
    return e.what();
  }
  return "";
}

TEST(ReconstructorConfig, DefaultsAreValidAndBadFieldsAreNamed) {
  const ReconstructorConfig defaults;
  EXPECT_NO_THROW(defaults.validate());
  // the defaults measured on the folds (docs/accuracy.md)
  EXPECT_EQ(defaults.k, 1024u);
  EXPECT_EQ(defaults.graph.max_step, 2u);
  EXPECT_EQ(defaults.graph.n_paths, 64u);
  EXPECT_EQ(defaults.blend, 64u);
  EXPECT_EQ(defaults.sensors, default_sensors());
  ReconstructorConfig c;
  c.k = 0;
  EXPECT_NE(message_of(c).find("ReconstructorConfig.k"), std::string::npos);
  c = ReconstructorConfig{};
  c.blend = c.graph.n_paths + 1;
  EXPECT_NE(message_of(c).find("ReconstructorConfig.blend"), std::string::npos);
  c = ReconstructorConfig{};
  c.smoothing_alpha = 0.0;
  EXPECT_NE(message_of(c).find("smoothing_alpha"), std::string::npos);
  c = ReconstructorConfig{};
  c.sensors = {"lwrist", "lwrist"};
  EXPECT_NE(message_of(c).find("given twice"), std::string::npos);
  for (double bad : {0.5, -1.0, std::numeric_limits<double>::infinity(), std::nan("")}) {
    c = ReconstructorConfig{};
    c.search_budget = bad;
    EXPECT_NE(message_of(c).find("ReconstructorConfig.search_budget"), std::string::npos) << bad;
  }
  c = ReconstructorConfig{};
  c.smoothing_spread = -0.1;
  EXPECT_NE(message_of(c).find("ReconstructorConfig.smoothing_spread"), std::string::npos);
  c = ReconstructorConfig{};
  c.search_budget = 0.0;  // exact search
  EXPECT_NO_THROW(c.validate());
  c = ReconstructorConfig{};
  c.solver.w_prior = -1.0;
  EXPECT_NE(message_of(c).find("ReconstructorConfig.solver"), std::string::npos);
  c = ReconstructorConfig{};
  c.mode = PoseMode::kOptimise;
  c.blend = c.graph.n_paths = 16;  // optimise raises both to its candidate count
  EXPECT_EQ(c.effective().blend, ReconstructorConfig::kOptimiseCandidates);
  EXPECT_EQ(c.effective().graph.n_paths, ReconstructorConfig::kOptimiseCandidates);
  c.blend = c.graph.n_paths = 64;  // and never lowers them
  EXPECT_EQ(c.effective().blend, 64u);
  EXPECT_EQ(c.effective().graph.n_paths, 64u);
}

TEST(ReconstructorConfig, TheOutputFilterFollowsTheNumberOfSensors) {
  // 1-2 sensors smooth more (issue 10's jitter target) and blend with a
  // narrower kernel; 3 or more keep the default-constructed settings
  const SensorCountDefaults one = sensor_count_defaults(1), two = sensor_count_defaults(2),
                            four = sensor_count_defaults(4);
  EXPECT_EQ(one.stages, 3u);
  EXPECT_DOUBLE_EQ(one.alpha, 0.6);
  EXPECT_DOUBLE_EQ(one.spread, 0.3);
  EXPECT_DOUBLE_EQ(one.blend_sigma, 2.0);
  EXPECT_EQ(two.stages, 2u);
  EXPECT_DOUBLE_EQ(two.alpha, 0.5);
  EXPECT_DOUBLE_EQ(two.spread, 0.3);
  EXPECT_DOUBLE_EQ(two.blend_sigma, 2.0);
  const ReconstructorConfig plain;
  EXPECT_EQ(four.stages, plain.smoothing_stages);
  EXPECT_DOUBLE_EQ(four.alpha, plain.smoothing_alpha);
  EXPECT_DOUBLE_EQ(four.spread, plain.smoothing_spread);
  EXPECT_DOUBLE_EQ(four.blend_sigma, plain.blend_sigma);
  EXPECT_DOUBLE_EQ(sensor_count_defaults(6).alpha, plain.smoothing_alpha);
  EXPECT_DOUBLE_EQ(sensor_count_defaults(6).blend_sigma, plain.blend_sigma);

  const ReconstructorConfig c = ReconstructorConfig::for_sensors({"rwrist"});
  ASSERT_EQ(c.sensors, std::vector<std::string>{"rwrist"});
  EXPECT_EQ(c.smoothing_stages, 3u);
  EXPECT_DOUBLE_EQ(c.smoothing_alpha, 0.6);
  EXPECT_DOUBLE_EQ(c.smoothing_spread, 0.3);
  EXPECT_DOUBLE_EQ(c.blend_sigma, 2.0);
  EXPECT_EQ(c.k, plain.k);  // everything else is the defaults
  EXPECT_NO_THROW(c.validate());
  const ReconstructorConfig d = ReconstructorConfig::for_sensors(default_sensors());
  EXPECT_DOUBLE_EQ(d.smoothing_alpha, plain.smoothing_alpha);
  EXPECT_DOUBLE_EQ(d.smoothing_spread, plain.smoothing_spread);
  EXPECT_DOUBLE_EQ(d.blend_sigma, plain.blend_sigma);
}

TEST(Reconstructor, OrientationsJoinTheSearchAndFixTheStreamMode) {
  const Synthetic d;
  ReconstructorConfig c = small_config();
  c.orientation_weight = 0.0;
  EXPECT_NE(message_of(c).find("ReconstructorConfig.orientation_weight"), std::string::npos);
  c = small_config();
  c.orientation_heading = {"pelvis"};
  EXPECT_NE(message_of(c).find("ReconstructorConfig.orientation_heading"), std::string::npos);
  c = small_config();
  c.orientation_window = 1;
  EXPECT_NE(message_of(c).find("ReconstructorConfig.orientation_window"), std::string::npos);
  c = small_config();
  Reconstructor rec(d.view, c);
  // clip 1 replayed with its site orientations turned by a world heading of 1 rad
  const double h = 0.5;
  for (std::size_t r = 40; r < 60; ++r) {
    const double a = 0.01 * static_cast<double>(r);  // the stored root_q: about +Y by 0.02 r
    const double q[4] = {0.0, std::sin(a + h), 0.0, std::cos(a + h)};
    const double quats[8] = {q[0], q[1], q[2], q[3], q[0], q[1], q[2], q[3]};
    const FramePose& p = rec.push(d.reading(r, {1, 2}).data(), quats);
    if (r >= 44) {
      EXPECT_EQ(p.database_frames.at(0), static_cast<std::int64_t>(r));
      EXPECT_NEAR(p.cost, 0.0, 1e-4);
    }
  }
  EXPECT_THROW(rec.push(d.reading(60, {1, 2}).data()), ReconstructionError);
  rec.reset();
  rec.push(d.reading(40, {1, 2}).data());
  const double identity[8] = {0, 0, 0, 1, 0, 0, 0, 1};
  EXPECT_THROW(rec.push(d.reading(41, {1, 2}).data(), identity), ReconstructionError);
}

TEST(Reconstructor, AngularVelocitiesJoinTheSearchAndFixTheStreamMode) {
  const Synthetic d;
  ReconstructorConfig c = small_config();
  c.angular_velocity_weight = 0.0;
  EXPECT_NE(message_of(c).find("ReconstructorConfig.angular_velocity_weight"), std::string::npos);
  c = small_config();
  c.angular_velocity_lowpass = 1.5;
  EXPECT_NE(message_of(c).find("ReconstructorConfig.angular_velocity_lowpass"), std::string::npos);
  c = small_config();
  c.angular_velocity_weight = 50.0;  // the rates decide the search
  Reconstructor rec(d.view, c);
  // the database's own rates of lwrist and rwrist (sites 1, 2)
  const std::vector<float> rates =
      angular_velocity_rows(d.view.site_orientations, d.view.root_yaw_rate, d.view.clip_index, Synthetic::kN,
                            Synthetic::kS, {1, 2}, d.view.fps);
  ASSERT_GT(std::fabs(rates[45 * 6 + 1]), 0.1);  // a real rate, not zero
  for (std::size_t r = 40; r < 60; ++r) {
    const double w[6] = {rates[r * 6], rates[r * 6 + 1], rates[r * 6 + 2],
                         rates[r * 6 + 3], rates[r * 6 + 4], rates[r * 6 + 5]};
    const FramePose& p = rec.push(d.reading(r, {1, 2}).data(), nullptr, w);
    if (r >= 48) {
      EXPECT_EQ(p.database_frames.at(0), static_cast<std::int64_t>(r));
      EXPECT_NEAR(p.cost, 0.0, 1e-3);
    }
  }
  // a non-finite rate is a missing sample: held, the sensor stays in
  const double gap[6] = {std::nan(""), 0, 0, rates[60 * 6 + 3], rates[60 * 6 + 4], rates[60 * 6 + 5]};
  EXPECT_EQ(rec.push(d.reading(60, {1, 2}).data(), nullptr, gap).sensors.size(), 2u);
  EXPECT_THROW(rec.push(d.reading(61, {1, 2}).data()), ReconstructionError);
  rec.reset();
  rec.push(d.reading(40, {1, 2}).data());
  EXPECT_THROW(rec.push(d.reading(41, {1, 2}).data(), nullptr, gap), ReconstructionError);
  // the same rates with the wrong sign fit no database path
  rec.reset();
  double cost = 0.0;
  for (std::size_t r = 40; r < 60; ++r) {
    const double w[6] = {-rates[r * 6], -rates[r * 6 + 1], -rates[r * 6 + 2],
                         -rates[r * 6 + 3], -rates[r * 6 + 4], -rates[r * 6 + 5]};
    cost = rec.push(d.reading(r, {1, 2}).data(), nullptr, w).cost;
  }
  EXPECT_GT(cost, 1.0);
}

TEST(Reconstructor, RefusesWhatTheDataCannotServe) {
  const Synthetic d;
  ReconstructorConfig c = small_config();
  c.k = Synthetic::kN + 1;
  EXPECT_THROW(Reconstructor(d.view, c), ReconstructionError);
  c = small_config();
  c.sensors = {"lwrist", "head"};
  EXPECT_THROW(Reconstructor(d.view, c), ReconstructionError);
}

TEST(Reconstructor, LocalRegressionLagsSmoothingAndReadingsBlock) {
  // docs/accuracy.md (n): the correction without orientations over the
  // readings only, each path's features averaged over its newest nodes, the
  // correction low-passed; each changes the output, the first frame (no
  // history, no state yet) equals the plain correction's, reset() forgets
  const Synthetic d;
  ReconstructorConfig base = correction_config();
  base.local_regression = 1.0;
  auto run = [&](const ReconstructorConfig& c, Reconstructor* keep = nullptr) {
    Reconstructor own(d.view, c);
    Reconstructor& rec = keep ? *keep : own;
    std::vector<std::vector<double>> out;
    for (std::size_t t = 0; t < 24; ++t) {
      std::vector<double> r = d.reading(45 + t, {1, 2});
      for (std::size_t i = 0; i < r.size(); ++i) r[i] += 0.8 * std::sin(1.7 * static_cast<double>(t) + static_cast<double>(i));
      out.push_back(rec.push(r.data()).rotations);
    }
    return out;
  };
  auto max_diff = [](const std::vector<std::vector<double>>& a, const std::vector<std::vector<double>>& b,
                     std::size_t from, std::size_t to) {
    double m = 0.0;
    for (std::size_t t = from; t < to; ++t)
      for (std::size_t i = 0; i < a[t].size(); ++i) m = std::max(m, std::fabs(a[t][i] - b[t][i]));
    return m;
  };
  ReconstructorConfig off = base;
  off.local_regression = 0.0;
  const auto plain = run(base), none = run(off);
  ASSERT_GT(max_diff(plain, none, 0, 24), 1e-6);  // the correction acts here
  ReconstructorConfig lags = base, smooth = base, readings = base;
  lags.local_regression_lags = 4;
  smooth.local_regression_smoothing = 0.5;
  readings.local_regression_readings_block = true;
  const auto with_lags = run(lags), smoothed = run(smooth), on_readings = run(readings);
  EXPECT_LT(max_diff(with_lags, plain, 0, 1), 1e-12);
  EXPECT_GT(max_diff(with_lags, plain, 1, 24), 1e-6);
  EXPECT_LT(max_diff(smoothed, plain, 0, 1), 1e-12);
  EXPECT_GT(max_diff(smoothed, plain, 1, 24), 1e-6);
  EXPECT_GT(max_diff(on_readings, plain, 0, 24), 1e-6);
  ReconstructorConfig all = lags;
  all.local_regression_smoothing = 0.5;
  all.local_regression_readings_block = true;
  Reconstructor rec(d.view, all);
  const auto first = run(all, &rec);
  rec.reset();
  const auto again = run(all, &rec);
  EXPECT_EQ(max_diff(first, again, 0, 24), 0.0);
  ReconstructorConfig bad = base;
  bad.local_regression_lags = 0;
  EXPECT_NE(message_of(bad).find("ReconstructorConfig.local_regression_lags"), std::string::npos);
  for (double gain : {0.0, 1.5, std::nan("")}) {
    bad = base;
    bad.local_regression_smoothing = gain;
    EXPECT_NE(message_of(bad).find("ReconstructorConfig.local_regression_smoothing"), std::string::npos) << gain;
  }
  bad = base;
  bad.local_regression_max_distance = -1.0;
  EXPECT_NE(message_of(bad).find("ReconstructorConfig.local_regression_max_distance"), std::string::npos);
}

TEST(Reconstructor, ReplayingAClipFollowsIt) {
  const Synthetic d;
  Reconstructor rec(d.view, small_config());
  const std::size_t start = Synthetic::kN / 2;
  for (std::size_t t = 0; t < 30; ++t) {
    const std::vector<double> r = d.reading(start + t, {1, 2});
    const FramePose& p = rec.push(r.data());
    ASSERT_EQ(p.rotations.size(), 4 * Synthetic::kJ);
    if (t < 8) continue;  // the window fills
    EXPECT_EQ(p.database_frames.at(0), static_cast<std::int64_t>(start + t));
    EXPECT_EQ(p.cost, 0.0);
    EXPECT_EQ(p.path_length, 8u);
    // the child's rotation is the database's (select, one path, no smoothing)
    for (int c = 0; c < 4; ++c)
      EXPECT_NEAR(p.rotations[4 + static_cast<std::size_t>(c)], d.rot[((start + t) * 2 + 1) * 4 + static_cast<std::size_t>(c)],
                  1e-7);
    EXPECT_NEAR(p.joint_positions[5], d.joints[(start + t) * 6 + 5], 1e-7);
    EXPECT_EQ(p.root_translation[1], 1.0);  // height
  }
  const ReconstructorStats st = rec.stats();
  EXPECT_EQ(st.frames, 30u);
  EXPECT_EQ(st.graph.frames, 30u);
  rec.reset();
  EXPECT_EQ(rec.stats().frames, 0u);
}

TEST(Reconstructor, HoldsShortGapsDropsLongOnesAndResumes) {
  const Synthetic d;
  ReconstructorConfig c = small_config();
  c.max_gap = 2;
  Reconstructor rec(d.view, c);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::size_t drops = 0;
  for (std::size_t t = 0; t < 20; ++t) {
    std::vector<double> r = d.reading(t, {1, 2});
    if (t >= 5 && t < 10) r[3] = nan;  // rwrist missing for 5 frames
    const FramePose& p = rec.push(r.data());
    drops += p.dropped.size();
    if (t < 7) {
      EXPECT_EQ(p.sensors, (std::vector<std::size_t>{0, 1})) << t;  // held for 2 frames
    } else if (t < 10) {
      EXPECT_EQ(p.sensors, (std::vector<std::size_t>{0})) << t;
    } else {
      EXPECT_EQ(p.sensors, (std::vector<std::size_t>{0, 1})) << t;  // back
    }
    if (t == 7) {
      ASSERT_EQ(p.dropped.size(), 1u);
      EXPECT_EQ(p.dropped[0].sensor, 1u);
      EXPECT_EQ(p.dropped[0].missing, 3u);
    }
  }
  EXPECT_EQ(drops, 1u);
  EXPECT_EQ(rec.stats().frames, 20u);
}

TEST(Reconstructor, NoSampleYetIsASensorError) {
  const Synthetic d;
  ReconstructorConfig c = small_config();
  c.max_gap = 0;  // a missing sample drops its sensor at once
  Reconstructor rec(d.view, c);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double r[6] = {nan, nan, nan, nan, nan, nan};
  EXPECT_THROW(rec.push(r), SensorError);
  const std::vector<double> good = d.reading(3, {1, 2});
  const std::vector<double> before = rec.push(good.data()).rotations;
  const FramePose& held = rec.push(r);  // nobody active: the previous pose, held
  EXPECT_TRUE(held.held);
  EXPECT_EQ(held.dropped.size(), 2u);
  EXPECT_EQ(held.rotations, before);
  EXPECT_EQ(rec.stats().frames, 1u);
}

TEST(Reconstructor, ConcurrentUseIsDetected) {
  const Synthetic d;
  Reconstructor rec(d.view, small_config());
  const std::vector<double> readings = [&] {
    std::vector<double> all;
    for (std::size_t t = 0; t < 5; ++t) {
      const std::vector<double> r = d.reading(t, {1, 2});
      all.insert(all.end(), r.begin(), r.end());
    }
    return all;
  }();
  // a push while run() is in progress (here from its callback) is refused
  EXPECT_THROW(rec.run(readings.data(), 5, std::nullopt,
                       [&](std::size_t, const FramePose&) { rec.push(readings.data()); }),
               ReconstructionError);
  const RunResult out = rec.run(readings.data(), 5);  // usable afterwards
  EXPECT_EQ(out.n_frames, 5u);
  EXPECT_EQ(out.rotations.size(), 5 * Synthetic::kJ * 4);
}

TEST(Reconstructor, AStreamWithOrientationsFitsTheNewestNodeOnly) {
  // local_regression_lags and _smoothing are for streams without
  // orientations (docs/accuracy.md (s)): with orientations the output is the
  // same whatever they are, while the orientation correction still acts
  const Synthetic d;
  ReconstructorConfig base = correction_config();
  base.orientation_local_regression = 1.0;
  auto run = [&](const ReconstructorConfig& c) {
    Reconstructor rec(d.view, c);
    std::vector<double> out;
    for (std::size_t t = 0; t < 24; ++t) {
      const double a = 0.01 * static_cast<double>(40 + t) + 0.2 * std::sin(1.3 * static_cast<double>(t));
      const double b = 0.15 * std::cos(0.9 * static_cast<double>(t));
      const double n = std::sqrt(1.0 + b * b);
      const double quats[8] = {0.0, std::sin(a), 0.0, std::cos(a), b / n, 0.0, 0.0, 1.0 / n};
      const FramePose& p = rec.push(d.reading(40 + t, {1, 2}).data(), quats);
      out.insert(out.end(), p.rotations.begin(), p.rotations.end());
    }
    return out;
  };
  ReconstructorConfig off = base, lagged = base;
  off.orientation_local_regression = 0.0;
  lagged.local_regression_lags = 4;
  lagged.local_regression_smoothing = 0.5;
  const auto plain = run(base), none = run(off), with_lags = run(lagged);
  double acts = 0.0;
  for (std::size_t i = 0; i < plain.size(); ++i) acts = std::max(acts, std::fabs(plain[i] - none[i]));
  EXPECT_GT(acts, 1e-6);
  EXPECT_EQ(with_lags, plain);
}

TEST(Reconstructor, OptimiseModeGivesUnitQuaternions) {
  const Synthetic d;
  ReconstructorConfig c = small_config();
  c.mode = PoseMode::kOptimise;
  c.blend = 4;
  Reconstructor rec(d.view, c);
  for (std::size_t t = 0; t < 12; ++t) {
    const std::vector<double> r = d.reading(t, {1, 2});
    const FramePose& p = rec.push(r.data());
    for (std::size_t j = 0; j < Synthetic::kJ; ++j) {
      const double* q = p.rotations.data() + 4 * j;
      EXPECT_NEAR(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3], 1.0, 1e-9);
    }
  }
}

}  // namespace
}  // namespace sparsemocap

namespace sparsemocap {
namespace {

// prepare(): a subset's search built ahead, on another thread while the
// stream is pushed, gives the same poses as the one built at the dropout.
TEST(Reconstructor, PreparedSubsetOnAnotherThreadChangesNothing) {
  const Synthetic d;
  const auto stream = [&](Reconstructor& rec) {
    std::vector<std::int64_t> frames;
    for (std::size_t t = 0; t < 30; ++t) {
      std::vector<double> r = d.reading(Synthetic::kN / 2 + t, {1, 2});
      if (t >= 10) r[3] = r[4] = r[5] = std::nan("");  // rwrist gone: dropped after max_gap
      frames.push_back(rec.push(r.data()).database_frames.at(0));
    }
    return frames;
  };
  Reconstructor lazy(d.view, small_config());
  const auto want = stream(lazy);
  Reconstructor ahead(d.view, small_config());
  std::thread worker([&] { ahead.prepare({0}); });
  for (std::size_t t = 0; t < 5; ++t) ahead.push(d.reading(Synthetic::kN / 2 + t, {1, 2}).data());
  worker.join();
  ahead.reset();
  EXPECT_EQ(stream(ahead), want);
  EXPECT_THROW(ahead.prepare({2}), ReconstructionError);
  EXPECT_THROW(ahead.prepare({1, 0}), ReconstructionError);
  EXPECT_THROW(ahead.prepare({}), ReconstructionError);
}

}  // namespace
}  // namespace sparsemocap
