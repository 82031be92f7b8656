// Search features of the k-NN step: the readings and their causal low-passes
// (issue 10). A frame's features are [s_t, l^1_t, ..., l^G_t], s_t the
// reading (3 values per sensor) and, per gain a_g,
//     l^g_t = a_g s_t + (1 - a_g) l^g_{t-1},   l^g_0 = s_0,
// run per database clip from its first frame and per stream from its first
// reading, so database and query features are made alike. On the HDM05 folds
// (4 sensors) the low-passes carry the recent past (each limb's gravity
// direction, the mean of a swing) that one reading lacks: the single-frame
// nearest neighbour drops from 24.8 to 21.3 cm leave one performer out.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace sparsemocap {

/// Throws InvalidArgument unless every gain is in (0, 1].
void check_lowpass_gains(const std::vector<double>& gains);

/// Database features [N, D * (1 + G)] (row-major, float) of readings `raw`
/// [N, D]: the readings, then one low-passed block per gain, each filter
/// restarted wherever clip_index changes (clips are contiguous row runs).
std::vector<float> lowpass_features(const float* raw, std::size_t n_rows, std::size_t dim,
                                    const std::int32_t* clip_index, const std::vector<double>& gains);

/// The stream side for one sensor: the low-passes of its readings.
class LowpassState {
 public:
  LowpassState() = default;  // not explicit: members default-initialise it in aggregates
  explicit LowpassState(std::size_t n_gains) : state_(3 * n_gains, 0.0) {}
  /// Feed one reading [3]; the gains are those of the constructor's count.
  void update(const double* reading, const std::vector<double>& gains);
  void reset() noexcept { started_ = false; }
  bool started() const noexcept { return started_; }
  /// The low-pass of gain g, [3].
  const double* value(std::size_t g) const noexcept { return state_.data() + 3 * g; }

 private:
  std::vector<double> state_;
  bool started_ = false;
};

}  // namespace sparsemocap
