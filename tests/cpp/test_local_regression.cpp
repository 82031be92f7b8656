// The local linear correction of a weighted average (local_regression.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <cstddef>
#include <random>
#include <vector>

#include "local_regression.hpp"

namespace sparsemocap {
namespace {

TEST(LocalRegression, CholeskySolvesASymmetricSystem) {
  std::vector<double> a = {4, 2, 0.6, 2, 5, 1, 0.6, 1, 3};
  const std::vector<double> want = {1.0, -2.0, 0.5};
  std::vector<double> b(3, 0.0);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) b[static_cast<std::size_t>(i)] += a[static_cast<std::size_t>(i * 3 + j)] * want[static_cast<std::size_t>(j)];
  ASSERT_TRUE(cholesky_solve(a, b, 3));
  for (std::size_t i = 0; i < 3; ++i) EXPECT_NEAR(b[i], want[i], 1e-12);
  std::vector<double> indefinite = {1, 2, 2, 1}, rhs = {1, 1};
  EXPECT_FALSE(cholesky_solve(indefinite, rhs, 2));
}

/// Candidates on an exact linear map y = a + B x (d = 3, m = 2).
struct LinearCase {
  std::size_t p = 40, d = 3, m = 2;
  std::vector<double> x, y, u, at;
  double b[3][2] = {{0.5, -1.0}, {2.0, 0.25}, {-0.75, 1.5}};
  LinearCase() {
    std::mt19937 rng(7);
    std::normal_distribution<double> n(0.0, 1.0);
    for (std::size_t i = 0; i < p; ++i) {
      double xi[3];
      for (double& v : xi) v = 0.3 + n(rng);  // not centred on the query
      x.insert(x.end(), xi, xi + 3);
      for (std::size_t k = 0; k < m; ++k) y.push_back(0.1 * static_cast<double>(k) + xi[0] * b[0][k] + xi[1] * b[1][k] + xi[2] * b[2][k]);
      u.push_back(0.5 + std::fabs(n(rng)));
    }
    at = {0.4, -0.2, 0.7};
  }
};

TEST(LocalRegression, RecoversTheMapsCorrectionAndVanishesWithAHugeRidge) {
  LinearCase c;
  LocalRegressionScratch s;
  std::vector<double> out(c.m);
  local_linear_correction(c.x.data(), c.y.data(), c.u.data(), c.p, c.d, c.m, c.at.data(), 1e-9, s, out.data());
  for (std::size_t k = 0; k < c.m; ++k) {
    const double want = -(c.at[0] * c.b[0][k] + c.at[1] * c.b[1][k] + c.at[2] * c.b[2][k]);
    EXPECT_NEAR(out[k], want, 1e-6) << k;
  }
  // a ridge shrinks the correction towards none; the weights' scale does not matter
  std::vector<double> mid(c.m), huge(c.m), scaled(c.m), u10 = c.u;
  local_linear_correction(c.x.data(), c.y.data(), c.u.data(), c.p, c.d, c.m, c.at.data(), 1.0, s, mid.data());
  local_linear_correction(c.x.data(), c.y.data(), c.u.data(), c.p, c.d, c.m, c.at.data(), 1e12, s, huge.data());
  for (double& w : u10) w *= 10.0;
  local_linear_correction(c.x.data(), c.y.data(), u10.data(), c.p, c.d, c.m, c.at.data(), 1.0, s, scaled.data());
  for (std::size_t k = 0; k < c.m; ++k) {
    EXPECT_LT(std::fabs(mid[k]), std::fabs(out[k]) + 1e-12);
    EXPECT_GT(std::fabs(mid[k]), 0.0);
    EXPECT_NEAR(huge[k], 0.0, 1e-9);
    EXPECT_NEAR(scaled[k], mid[k], 1e-12);
  }
}

TEST(LocalRegression, MaxDistanceScalesAnExtrapolatingCorrection) {
  LinearCase c;
  LocalRegressionScratch s;
  std::vector<double> free(c.m), far(c.m), near(c.m), out(c.m);
  const double d = local_linear_correction(c.x.data(), c.y.data(), c.u.data(), c.p, c.d, c.m, c.at.data(), 1.0, s,
                                           free.data());
  // d is the Mahalanobis length sqrt(at^T (C + r I)^-1 at), here against a direct computation
  double total = 0.0, mean[3] = {0, 0, 0}, cov[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
  for (std::size_t i = 0; i < c.p; ++i) total += c.u[i];
  for (std::size_t i = 0; i < c.p; ++i)
    for (std::size_t a = 0; a < 3; ++a) mean[a] += c.u[i] / total * c.x[i * 3 + a];
  for (std::size_t i = 0; i < c.p; ++i)
    for (std::size_t a = 0; a < 3; ++a)
      for (std::size_t b = 0; b < 3; ++b)
        cov[a * 3 + b] += c.u[i] / total * (c.x[i * 3 + a] - mean[a]) * (c.x[i * 3 + b] - mean[b]);
  const double ridge = (cov[0] + cov[4] + cov[8]) / 3.0 + 1e-12;
  std::vector<double> a(cov, cov + 9), z = c.at;
  for (std::size_t k = 0; k < 3; ++k) a[k * 4] += ridge;
  ASSERT_TRUE(cholesky_solve(a, z, 3));
  EXPECT_NEAR(d, std::sqrt(c.at[0] * z[0] + c.at[1] * z[1] + c.at[2] * z[2]), 1e-12);
  ASSERT_GT(d, 0.1);
  // a limit above d changes nothing; below it scales the whole correction by limit / d
  local_linear_correction(c.x.data(), c.y.data(), c.u.data(), c.p, c.d, c.m, c.at.data(), 1.0, s, far.data(), 2.0 * d);
  local_linear_correction(c.x.data(), c.y.data(), c.u.data(), c.p, c.d, c.m, c.at.data(), 1.0, s, near.data(), 0.25 * d);
  for (std::size_t k = 0; k < c.m; ++k) {
    EXPECT_EQ(far[k], free[k]);
    EXPECT_NEAR(near[k], 0.25 * free[k], 1e-12);
  }
  // degenerate: no correction, distance 0
  EXPECT_EQ(local_linear_correction(c.x.data(), c.y.data(), c.u.data(), 1, c.d, c.m, c.at.data(), 1.0, s,
                                    out.data(), 1.0),
            0.0);
}

TEST(LocalRegression, DegenerateFitsGiveNoCorrection) {
  LinearCase c;
  LocalRegressionScratch s;
  std::vector<double> out(c.m, 9.0);
  local_linear_correction(c.x.data(), c.y.data(), c.u.data(), 1, c.d, c.m, c.at.data(), 1.0, s, out.data());
  for (double v : out) EXPECT_EQ(v, 0.0);
  const std::vector<double> same(c.p * c.d, 0.5);  // no spread in the features
  out.assign(c.m, 9.0);
  local_linear_correction(same.data(), c.y.data(), c.u.data(), c.p, c.d, c.m, c.at.data(), 1.0, s, out.data());
  for (double v : out) EXPECT_NEAR(v, 0.0, 1e-12);  // rounding of the mean only
}

}  // namespace
}  // namespace sparsemocap
