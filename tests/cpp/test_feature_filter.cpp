#include <gtest/gtest.h>

#include <cmath>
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

TEST(FeatureFilter, OrientationFeaturesAreHeadingFree) {
  // two sensors: one yawed by 90 degrees, one pitched by 90 degrees about x after the same yaw
  const double s = std::sqrt(0.5);
  const double yaw90[4] = {0, s, 0, s};
  // R_y(90) * R_x(90) = (s*s, s*s, -s*s, s*s) in x y z w
  const double both[4] = {0.5, 0.5, -0.5, 0.5};
  const double quats[8] = {yaw90[0], yaw90[1], yaw90[2], yaw90[3], both[0], both[1], both[2], both[3]};
  float out[18];
  orientation_features(quats, 2, {0}, out);
  // in the first sensor's heading: the first is the identity, the second R_x(90)
  const float identity[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  const float rx90[9] = {1, 0, 0, 0, 0, -1, 0, 1, 0};
  for (int i = 0; i < 9; ++i) {
    EXPECT_NEAR(out[i], identity[i], 1e-6);
    EXPECT_NEAR(out[9 + i], rx90[i], 1e-6);
  }
  // a common heading and a scaled quaternion change nothing; the rows use the stored sites
  const float stored[12] = {0, 0, 0, 1, 0.5f, 0.5f, -0.5f, 0.5f, 0, 2 * static_cast<float>(s), 0, 2 * static_cast<float>(s)};
  const std::vector<float> rows = orientation_feature_rows(stored, 1, 3, {2, 1}, {0});
  ASSERT_EQ(rows.size(), 18u);
  for (int i = 0; i < 18; ++i) EXPECT_NEAR(rows[i], out[i], 1e-6);
  EXPECT_THROW(orientation_feature_rows(stored, 1, 3, {2, 1}, {}), InvalidArgument);
  EXPECT_THROW(orientation_feature_rows(stored, 1, 3, {3}, {0}), InvalidArgument);
}
