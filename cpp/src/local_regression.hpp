// The local linear correction of a weighted average (issue 10,
// docs/accuracy.md (l)). Private to the library.
//
// A kernel (Nadaraya-Watson) average of candidates sum_i w_i y_i is biased
// wherever the candidates' features x_i are not spread evenly around the
// query's: the weighted mean of the x_i is not the query. A local linear
// estimate removes that first-order bias. Fit y_i ~ a + B x_i by weighted
// ridge regression (x_i relative to the query, so the query is x = 0, and
// weights u_i), then move the fit from the point x_at (the average's own
// mean feature) to the query: correction = -x_at^T B. With the centred data
// (x_c = x - x_m, y_c = y - y_m under u), B = (C + r I)^-1 X_c^T U Y_c, so
// the correction is -sum_i u_i (z . x_c,i) y_c,i with z = (C + r I)^-1 x_at:
// one D x D solve for a vector, never the D x M matrix B. The ridge r is
// lambda times the mean variance trace(C) / D (lambda dimensionless).
//
// The fit is linear: far outside the candidates' spread it extrapolates.
// The length of the move from x_at to the query in the candidates' ridged
// covariance, d = sqrt(x_at^T (C + r I)^-1 x_at) = sqrt(x_at . z), comes
// for free; with `max_distance` > 0 the correction is scaled by
// min(1, max_distance / d) (docs/accuracy.md (n): on a small database a
// query about ten standard deviations outside every candidate made a take
// 3.8 cm worse).
#pragma once

#include <cmath>
#include <cstddef>
#include <vector>

namespace sparsemocap {

/// Solves (A) z = b in place for a symmetric positive definite row-major
/// n x n A (overwritten by its Cholesky factor) and b (overwritten by z).
/// Returns false if A is not positive definite.
inline bool cholesky_solve(std::vector<double>& a, std::vector<double>& b, std::size_t n) {
  for (std::size_t j = 0; j < n; ++j) {
    double d = a[j * n + j];
    for (std::size_t k = 0; k < j; ++k) d -= a[j * n + k] * a[j * n + k];
    if (!(d > 0.0)) return false;
    const double l = std::sqrt(d);
    a[j * n + j] = l;
    for (std::size_t i = j + 1; i < n; ++i) {
      double s = a[i * n + j];
      for (std::size_t k = 0; k < j; ++k) s -= a[i * n + k] * a[j * n + k];
      a[i * n + j] = s / l;
    }
  }
  for (std::size_t i = 0; i < n; ++i) {  // L y = b
    double s = b[i];
    for (std::size_t k = 0; k < i; ++k) s -= a[i * n + k] * b[k];
    b[i] = s / a[i * n + i];
  }
  for (std::size_t i = n; i-- > 0;) {  // L^T z = y
    double s = b[i];
    for (std::size_t k = i + 1; k < n; ++k) s -= a[k * n + i] * b[k];
    b[i] = s / a[i * n + i];
  }
  return true;
}

/// Scratch of local_linear_correction (reused: no allocation after warm-up).
struct LocalRegressionScratch {
  std::vector<double> mean_x, mean_y, cov, z, proj;
};

/// The correction [m] of the point x_at [d] to the query (x = 0) of the
/// weighted ridge fit y ~ a + B x over p candidates: x [p, d], y [p, m]
/// row-major, weights u [p] (any positive scale), ridge `lambda` > 0
/// (relative to the mean variance). Writes zeros when the fit is degenerate
/// (fewer than two candidates, no spread). `max_distance` > 0 scales the
/// correction by min(1, max_distance / d), d the Mahalanobis length of the
/// move (above); 0 = no limit. Returns d (0 when degenerate).
inline double local_linear_correction(const double* x, const double* y, const double* u, std::size_t p,
                                      std::size_t d, std::size_t m, const double* x_at, double lambda,
                                      LocalRegressionScratch& s, double* out, double max_distance = 0.0) {
  for (std::size_t k = 0; k < m; ++k) out[k] = 0.0;
  double total = 0.0;
  for (std::size_t i = 0; i < p; ++i) total += u[i];
  if (p < 2 || !(total > 0.0)) return 0.0;
  s.mean_x.assign(d, 0.0);
  s.mean_y.assign(m, 0.0);
  for (std::size_t i = 0; i < p; ++i) {
    const double w = u[i] / total;
    for (std::size_t c = 0; c < d; ++c) s.mean_x[c] += w * x[i * d + c];
    for (std::size_t k = 0; k < m; ++k) s.mean_y[k] += w * y[i * m + k];
  }
  s.cov.assign(d * d, 0.0);
  for (std::size_t i = 0; i < p; ++i) {
    const double w = u[i] / total;
    const double* xi = x + i * d;
    for (std::size_t a = 0; a < d; ++a) {
      const double va = w * (xi[a] - s.mean_x[a]);
      for (std::size_t b = 0; b <= a; ++b) s.cov[a * d + b] += va * (xi[b] - s.mean_x[b]);
    }
  }
  double trace = 0.0;
  for (std::size_t a = 0; a < d; ++a) {
    trace += s.cov[a * d + a];
    for (std::size_t b = 0; b < a; ++b) s.cov[b * d + a] = s.cov[a * d + b];
  }
  if (!(trace > 0.0)) return 0.0;
  const double ridge = lambda * trace / static_cast<double>(d) + 1e-12;
  for (std::size_t a = 0; a < d; ++a) s.cov[a * d + a] += ridge;
  s.z.assign(x_at, x_at + d);
  if (!cholesky_solve(s.cov, s.z, d)) return 0.0;
  double dist2 = 0.0;
  for (std::size_t c = 0; c < d; ++c) dist2 += x_at[c] * s.z[c];
  const double dist = std::sqrt(dist2 > 0.0 ? dist2 : 0.0);
  const double factor = max_distance > 0.0 && dist > max_distance ? max_distance / dist : 1.0;
  for (std::size_t i = 0; i < p; ++i) {
    const double* xi = x + i * d;
    double proj = 0.0;
    for (std::size_t c = 0; c < d; ++c) proj += s.z[c] * (xi[c] - s.mean_x[c]);
    const double w = factor * u[i] / total * proj;
    for (std::size_t k = 0; k < m; ++k) out[k] -= w * (y[i * m + k] - s.mean_y[k]);
  }
  return dist;
}

}  // namespace sparsemocap
