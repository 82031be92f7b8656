#include <gtest/gtest.h>

#include <cstring>

#include "sparsemocap/version.hpp"

TEST(Version, MatchesHeaderMacro) {
  EXPECT_STREQ(sparsemocap::version(), SPARSEMOCAP_VERSION);
  EXPECT_GT(std::strlen(sparsemocap::version()), 4u);
}
