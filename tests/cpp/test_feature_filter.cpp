#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "sparsemocap/errors.hpp"
#include "sparsemocap/feature_filter.hpp"

using namespace sparsemocap;

TEST(FeatureFilter, LowpassBlocksRestartPerClip) {
  // two clips of 3 and 2 rows, 2 columns
  const std::vector<float> raw = {1, 10, 3, 10, 5, 10, 7, 0, 9, 0};
  const std::vector<std::int32_t> clip = {0, 0, 0, 1, 1};
  const std::vector<float> f = lowpass_features(raw.data(), 5, 2, clip.data(), {0.5});
  ASSERT_EQ(f.size(), 5u * 4u);
  const float expected_lp[5][2] = {{1, 10}, {2, 10}, {3.5f, 10}, {7, 0}, {8, 0}};
  for (int r = 0; r < 5; ++r) {
    EXPECT_EQ(f[r * 4 + 0], raw[r * 2 + 0]);
    EXPECT_EQ(f[r * 4 + 1], raw[r * 2 + 1]);
    EXPECT_FLOAT_EQ(f[r * 4 + 2], expected_lp[r][0]);
    EXPECT_FLOAT_EQ(f[r * 4 + 3], expected_lp[r][1]);
  }
}

TEST(FeatureFilter, StreamStateMatchesTheDatabaseFilter) {
  const std::vector<float> raw = {1, 2, 3, 4, 5, 6, 7, 8, 9, -1, -2, -3};
  const std::vector<std::int32_t> clip(4, 0);
  const std::vector<double> gains = {0.3, 0.1};
  const std::vector<float> f = lowpass_features(raw.data(), 4, 3, clip.data(), gains);
  LowpassState s(2);
  for (int r = 0; r < 4; ++r) {
    const double x[3] = {raw[r * 3], raw[r * 3 + 1], raw[r * 3 + 2]};
    s.update(x, gains);
    for (int g = 0; g < 2; ++g)
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(s.value(g)[c], f[r * 9 + 3 * (1 + g) + c], 1e-5);
  }
  s.reset();
  const double x[3] = {4, 5, 6};
  s.update(x, gains);
  EXPECT_EQ(s.value(1)[2], 6.0);
}

TEST(FeatureFilter, NoGainsIsTheReadings) {
  const std::vector<float> raw = {1, 2, 3};
  const std::vector<std::int32_t> clip = {0};
  EXPECT_EQ(lowpass_features(raw.data(), 1, 3, clip.data(), {}), raw);
  EXPECT_THROW(lowpass_features(raw.data(), 1, 3, clip.data(), {0.0}), InvalidArgument);
  EXPECT_THROW(check_lowpass_gains({1.5}), InvalidArgument);
}
