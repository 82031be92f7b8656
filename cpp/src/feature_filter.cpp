#include "sparsemocap/feature_filter.hpp"

#include <cmath>
#include <string>

#include "sparsemocap/errors.hpp"

namespace sparsemocap {

void check_lowpass_gains(const std::vector<double>& gains) {
  for (double a : gains)
    if (!(a > 0.0 && a <= 1.0))
      throw InvalidArgument("feature low-pass gain must be in (0, 1], got " + std::to_string(a));
}

std::vector<float> lowpass_features(const float* raw, std::size_t n_rows, std::size_t dim,
                                    const std::int32_t* clip_index, const std::vector<double>& gains) {
  check_lowpass_gains(gains);
  const std::size_t G = gains.size(), W = dim * (1 + G);
  std::vector<float> out(n_rows * W);
  std::vector<double> state(dim * G);
  for (std::size_t r = 0; r < n_rows; ++r) {
    const float* x = raw + r * dim;
    float* row = out.data() + r * W;
    const bool start = r == 0 || clip_index[r] != clip_index[r - 1];
    for (std::size_t i = 0; i < dim; ++i) row[i] = x[i];
    for (std::size_t g = 0; g < G; ++g)
      for (std::size_t i = 0; i < dim; ++i) {
        double& s = state[g * dim + i];
        const double v = static_cast<double>(x[i]);
        s = start ? v : s + gains[g] * (v - s);
        row[dim * (1 + g) + i] = static_cast<float>(s);
      }
  }
  return out;
}

void LowpassState::update(const double* reading, const std::vector<double>& gains) {
  for (std::size_t g = 0; g < gains.size() && 3 * g < state_.size(); ++g)
    for (std::size_t c = 0; c < 3; ++c) {
      double& s = state_[3 * g + c];
      s = started_ ? s + gains[g] * (reading[c] - s) : reading[c];
    }
  started_ = true;
}

}  // namespace sparsemocap
