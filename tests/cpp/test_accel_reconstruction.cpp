// Acceleration reconstruction: re-simulated specific force against analytic
// motions, the separable k x k form against the direct formula, the
// vectorised nearest-source kernel against brute force, and validation.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "sparsemocap/accel_reconstruction.hpp"
#include "sparsemocap/errors.hpp"

namespace {

using sparsemocap::AccelReconstructor;
using sparsemocap::AccelStencil;
using sparsemocap::InvalidArgument;
using sparsemocap::KinematicsView;

constexpr double kPi = 3.14159265358979323846;

/// A hand-built database of sensor kinematics, frame by frame.
struct TinyDb {
  std::size_t sites = 1;
  float fps = 30.0f;
  std::vector<std::int32_t> clip;
  std::vector<float> pos, ori, vel, height, yaw_rate;

  explicit TinyDb(std::size_t n_sites, float rate = 30.0f) : sites(n_sites), fps(rate) {}

  /// Adds a frame; `p` holds 3 values per site, `q` 4 per site (empty =
  /// identity).
  std::int64_t add(std::int32_t c, const std::vector<float>& p, std::vector<float> q = {},
                   std::vector<float> v = {0, 0, 0}, float h = 1.0f, float w = 0.0f) {
    if (q.empty())
      for (std::size_t s = 0; s < sites; ++s) q.insert(q.end(), {0.f, 0.f, 0.f, 1.f});
    clip.push_back(c);
    pos.insert(pos.end(), p.begin(), p.end());
    ori.insert(ori.end(), q.begin(), q.end());
    vel.insert(vel.end(), v.begin(), v.end());
    height.push_back(h);
    yaw_rate.push_back(w);
    return static_cast<std::int64_t>(clip.size()) - 1;
  }

  KinematicsView view() const {
    KinematicsView k;
    k.n_frames = clip.size();
    k.n_sites = sites;
    k.clip_index = clip.data();
    k.site_positions = pos.data();
    k.site_orientations = ori.data();
    k.root_velocity = vel.data();
    k.root_height = height.data();
    k.root_yaw_rate = yaw_rate.data();
    k.fps = fps;
    return k;
  }
};

std::vector<float> force(const AccelReconstructor& r, std::int64_t i, std::int64_t j) {
  std::vector<float> f(r.n_components());
  r.specific_force(i, j, f.data());
  return f;
}

// A site swinging along x on a static root: the central stencil gives exactly
// the finite difference and, to O(dt^2), the analytic acceleration; the
// sensor reads +9.81 along its up axis.
TEST(AccelReconstruction, SinusoidMatchesFiniteDifferenceAndAnalytic) {
  TinyDb db(1);
  const double A = 0.3, omega = 2 * kPi * 0.7, dt = 1.0 / 30.0;
  auto x = [&](int n) { return A * std::sin(omega * n * dt); };
  for (int n = 0; n < 40; ++n) db.add(0, {static_cast<float>(x(n)), 0.5f, 0.1f});
  const AccelReconstructor r(db.view(), {0});
  for (int n = 1; n < 39; ++n) {
    const auto f = force(r, n, n + 1);
    const double fd = (static_cast<double>(db.pos[3 * (n - 1)]) - 2.0 * db.pos[3 * n] +
                       db.pos[3 * (n + 1)]) / (dt * dt);
    EXPECT_NEAR(f[0], fd, 1e-3) << n;
    const double analytic = -A * omega * omega * std::sin(omega * n * dt);
    EXPECT_NEAR(f[0], analytic, A * std::pow(omega, 4) * dt * dt / 12.0 + 0.02) << n;
    EXPECT_NEAR(f[1], 9.81, 1e-3);
    EXPECT_NEAR(f[2], 0.0, 1e-3);
  }
}

// The sensor frame: a sensor turned +90 deg about X has its -z axis up, so at
// rest it reads -9.81 on z; with the backward stencil the same.
TEST(AccelReconstruction, GravityInSensorFrame) {
  TinyDb db(2);
  const float s = static_cast<float>(std::sqrt(0.5));
  const std::vector<float> q = {0, 0, 0, 1, s, 0, 0, s};  // site 0 identity, site 1 R_x(90)
  for (int n = 0; n < 3; ++n) db.add(0, {0.1f, 0.2f, 0.3f, -0.1f, 0.5f, 0.0f}, q);
  for (AccelStencil st : {AccelStencil::kCentral, AccelStencil::kBackward}) {
    const AccelReconstructor r(db.view(), {0, 1}, {}, st);
    const auto f = force(r, 1, 2);
    EXPECT_NEAR(f[0], 0.0, 1e-4);
    EXPECT_NEAR(f[1], 9.81, 1e-4);
    EXPECT_NEAR(f[2], 0.0, 1e-4);
    EXPECT_NEAR(f[3], 0.0, 1e-4);
    EXPECT_NEAR(f[4], 0.0, 1e-4);
    EXPECT_NEAR(f[5], -9.81, 1e-4);
  }
}

// A root translating at constant velocity (heading frame, no turn) with a
// rigid offset: no acceleration, whatever the heading-frame velocity.
TEST(AccelReconstruction, ConstantRootVelocityIsUnaccelerated) {
  TinyDb db(1);
  for (int n = 0; n < 5; ++n) db.add(0, {0.2f, -0.3f, 0.4f}, {}, {0.7f, 0.0f, 1.3f}, 0.95f);
  const AccelReconstructor r(db.view(), {0});
  const auto f = force(r, 2, 3);
  EXPECT_NEAR(f[0], 0.0, 1e-3);
  EXPECT_NEAR(f[1], 9.81, 1e-3);
  EXPECT_NEAR(f[2], 0.0, 1e-3);
}

// Walking on a circle: constant forward speed v along +Z and yaw rate w. The
// root accelerates by w v along +X (heading frame); a rigid site at offset p
// adds -w^2 (p.x, 0, p.z). The sensor turns with the heading.
TEST(AccelReconstruction, TurningRootGivesCentripetalAcceleration) {
  TinyDb db(1);
  const float v = 1.5f, w = 1.0f;
  const std::vector<float> p = {0.3f, 0.1f, -0.2f};
  for (int n = 0; n < 5; ++n) db.add(0, p, {}, {0.0f, 0.0f, v}, 1.0f, w);
  for (AccelStencil st : {AccelStencil::kCentral, AccelStencil::kBackward}) {
    const AccelReconstructor r(db.view(), {0}, {}, st);
    const auto f = force(r, 2, 3);
    // The backward stencil reads the middle frame's acceleration in the
    // newest frame's heading, turned by w dt: an O(dt) error.
    const double tol = st == AccelStencil::kCentral ? 0.02 : 0.1;
    EXPECT_NEAR(f[0], w * v - w * w * p[0], tol);
    EXPECT_NEAR(f[1], 9.81, 1e-3);
    EXPECT_NEAR(f[2], -w * w * p[2], tol);
  }
}

// The frame before a clip's first frame is the frame itself (the step
// pred(i) -> i is then zero).
TEST(AccelReconstruction, SourcePredecessorStaysInClip) {
  TinyDb db(1);
  db.add(0, {0, 0, 0});
  db.add(0, {0, 0, 0});
  db.add(1, {0, 0, 0});
  db.add(1, {0, 0, 0});
  const AccelReconstructor r(db.view(), {0});
  EXPECT_EQ(r.source_predecessor(0), 0);
  EXPECT_EQ(r.source_predecessor(1), 0);
  EXPECT_EQ(r.source_predecessor(2), 2);
  EXPECT_EQ(r.source_predecessor(3), 2);
  EXPECT_THROW(r.source_predecessor(4), InvalidArgument);
  EXPECT_THROW(r.source_predecessor(-1), InvalidArgument);
}

/// Random kinematics: several clips, random site poses, root motion.
TinyDb random_db(std::size_t n_frames, std::size_t n_sites, std::uint32_t seed) {
  TinyDb db(n_sites);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  std::int32_t c = 0;
  for (std::size_t n = 0; n < n_frames; ++n) {
    if (n > 0 && rng() % 17 == 0) ++c;
    std::vector<float> p, q;
    for (std::size_t s = 0; s < n_sites; ++s) {
      p.insert(p.end(), {0.5f * u(rng), 0.5f * u(rng), 0.5f * u(rng)});
      float x = u(rng), y = u(rng), z = u(rng), w = u(rng);
      const float norm = std::sqrt(x * x + y * y + z * z + w * w) + 1e-3f;
      q.insert(q.end(), {x / norm, y / norm, z / norm, w / norm});
    }
    db.add(c, p, q, {2 * u(rng), 0.3f * u(rng), 2 * u(rng)}, 1.0f + 0.1f * u(rng), 2 * u(rng));
  }
  return db;
}

// The separable form (prepare_sources + prepare_targets + kernel) gives the
// distance of the direct formula, for both stencils, with weights, including
// sources at a clip's first frame.
TEST(AccelReconstruction, SeparableFormEqualsDirectFormula) {
  const TinyDb db = random_db(200, 7, 11);
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-15.0f, 15.0f);
  for (AccelStencil st : {AccelStencil::kCentral, AccelStencil::kBackward}) {
    const AccelReconstructor r(db.view(), {4, 0, 2, 6}, {1.0f, 0.5f, 2.0f, 0.0f}, st);
    const std::size_t C = r.n_components();
    std::vector<std::int64_t> src, dst;
    for (int n = 0; n < 23; ++n) src.push_back(static_cast<std::int64_t>(rng() % 200));
    src.push_back(0);
    for (int n = 0; n < 19; ++n) dst.push_back(static_cast<std::int64_t>(rng() % 200));
    std::vector<float> ms(C), mt(C);
    for (auto& v : ms) v = u(rng);
    for (auto& v : mt) v = u(rng);
    const std::size_t xs = src.size() + 3, ys = dst.size() + 1;  // strides larger than counts
    std::vector<float> X(C * xs), Y(C * ys);
    r.prepare_sources(src.data(), src.size(), ms.data(), X.data(), xs);
    r.prepare_targets(dst.data(), dst.size(), mt.data(), Y.data(), ys);
    const float* measured = st == AccelStencil::kCentral ? ms.data() : mt.data();
    for (std::size_t a = 0; a < src.size(); ++a)
      for (std::size_t b = 0; b < dst.size(); ++b) {
        double d2 = 0.0;
        for (std::size_t c = 0; c < C; ++c) {
          const double e = static_cast<double>(X[c * xs + a]) + Y[c * ys + b];
          d2 += e * e;
        }
        const double direct = r.distance(src[a], dst[b], measured);
        EXPECT_NEAR(std::sqrt(d2), direct, 2e-3 + 1e-5 * direct) << a << " " << b;
      }
  }
}

// Weights act like the k-NN metric: d^2 = sum_s w_s |f_s - m_s|^2.
TEST(AccelReconstruction, DistanceUsesSearchMetric) {
  const TinyDb db = random_db(20, 3, 3);
  const AccelReconstructor one(db.view(), {0, 2}, {});
  const AccelReconstructor weighted(db.view(), {0, 2}, {4.0f, 0.25f});
  const std::vector<float> m = {1, 2, 3, -1, 0, 9};
  const auto f = force(one, 5, 9);
  double e0 = 0, e1 = 0;
  for (int c = 0; c < 3; ++c) {
    e0 += std::pow(f[static_cast<std::size_t>(c)] - m[static_cast<std::size_t>(c)], 2);
    e1 += std::pow(f[static_cast<std::size_t>(3 + c)] - m[static_cast<std::size_t>(3 + c)], 2);
  }
  EXPECT_NEAR(one.distance(5, 9, m.data()), std::sqrt(e0 + e1), 1e-3);
  EXPECT_NEAR(weighted.distance(5, 9, m.data()), std::sqrt(4 * e0 + 0.25 * e1), 1e-3);
}

// The vectorised kernel equals a brute-force scan: fixed component counts
// (3 .. 21) and the generic path (24, 5), odd sizes, ties to the lower source.
TEST(AccelReconstruction, NearestSourcesMatchesBruteForce) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(-3.0f, 3.0f);
  for (std::size_t C : {3u, 6u, 12u, 21u, 24u, 5u}) {
    for (std::size_t nx : {1u, 7u, 70u}) {
      for (std::size_t ny : {1u, 13u, 130u}) {
        std::vector<float> X(C * nx), Y(C * ny);
        for (auto& v : X) v = u(rng);
        for (auto& v : Y) v = u(rng);
        if (nx > 3)  // a duplicate source: the tie must go to the lower one
          for (std::size_t c = 0; c < C; ++c) X[c * nx + 3] = X[c * nx + 1];
        std::vector<float> d2(ny);
        std::vector<std::int32_t> best(ny);
        AccelReconstructor::nearest_sources(X.data(), nx, nx, Y.data(), ny, ny, C, d2.data(),
                                            best.data());
        for (std::size_t m = 0; m < ny; ++m) {
          float bd = std::numeric_limits<float>::infinity();
          std::int32_t bi = -1;
          for (std::size_t n = 0; n < nx; ++n) {
            float d = 0.0f;
            for (std::size_t c = 0; c < C; ++c) {
              const float r = X[c * nx + n] + Y[c * ny + m];
              d += r * r;
            }
            if (d < bd) {
              bd = d;
              bi = static_cast<std::int32_t>(n);
            }
          }
          ASSERT_EQ(best[m], bi) << C << " " << nx << " " << ny << " " << m;
          ASSERT_FLOAT_EQ(d2[m], bd);
        }
      }
    }
  }
  float d2 = 0.0f;
  std::int32_t best = 0;
  AccelReconstructor::nearest_sources(nullptr, 0, 0, nullptr, 1, 1, 3, &d2, &best);
  EXPECT_EQ(best, -1);
  EXPECT_TRUE(std::isinf(d2));
}

TEST(AccelReconstruction, Validation) {
  TinyDb db(2);
  db.add(0, {0, 0, 0, 0, 0, 0});
  db.add(0, {0, 0, 0, 0, 0, 0});
  const KinematicsView good = db.view();
  EXPECT_NO_THROW(AccelReconstructor(good, {0, 1}));
  EXPECT_THROW(AccelReconstructor(good, {}), InvalidArgument);
  EXPECT_THROW(AccelReconstructor(good, {2}), InvalidArgument);
  EXPECT_THROW(AccelReconstructor(good, {1, 1}), InvalidArgument);
  EXPECT_THROW(AccelReconstructor(good, {0, 1}, {1.0f}), InvalidArgument);
  EXPECT_THROW(AccelReconstructor(good, {0}, {-1.0f}), InvalidArgument);
  EXPECT_THROW(AccelReconstructor(good, {0}, {std::nanf("")}), InvalidArgument);
  KinematicsView v = good;
  v.fps = 0.0f;
  EXPECT_THROW(AccelReconstructor(v, {0}), InvalidArgument);
  v = good;
  v.root_yaw_rate = nullptr;
  EXPECT_THROW(AccelReconstructor(v, {0}), InvalidArgument);
  EXPECT_NO_THROW(v.validate(false));
  v = good;
  v.clip_index = nullptr;
  EXPECT_THROW(v.validate(false), InvalidArgument);
  v = good;
  v.n_frames = 0;
  EXPECT_THROW(v.validate(false), InvalidArgument);
  const AccelReconstructor r(good, {0});
  float out[3];
  EXPECT_THROW(r.specific_force(0, 2, out), InvalidArgument);
  EXPECT_THROW(r.distance(0, 1, nullptr), InvalidArgument);
  std::int64_t frame = 0;
  float X[3];
  EXPECT_THROW(r.prepare_sources(&frame, 1, nullptr, X, 1), InvalidArgument);  // central needs it
  EXPECT_NO_THROW(r.prepare_targets(&frame, 1, nullptr, X, 1));
}

}  // namespace
