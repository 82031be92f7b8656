// KdTree against nanoflann, an independent exact k-d tree (the dependency the
// project was specified with; the library's own search replaced it, and it is
// kept as this second reference). nanoflann computes squared L2 distances in
// its own order of operations, so distances agree to float rounding, and the
// hit sets agree wherever the k-th distance is not tied.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <random>
#include <vector>

#include <nanoflann.hpp>

#include "sparsemocap/knn.hpp"

namespace {

using sparsemocap::Hit;
using sparsemocap::KdTree;

// Row-major [n, dim] floats, the layout nanoflann reads through this adaptor.
struct Rows {
  const std::vector<float>& data;
  std::size_t dim;
  std::size_t kdtree_get_point_count() const { return data.size() / dim; }
  float kdtree_get_pt(std::size_t row, std::size_t col) const { return data[row * dim + col]; }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};

using NanoTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, Rows>, Rows, -1, std::size_t>;

struct Case {
  std::size_t n, dim, k, leaf;
  bool clustered;  // many near-duplicate rows, as consecutive mocap frames are
};

// Rows scaled by sqrt(w) give nanoflann the weighted metric of KdTree.
std::vector<float> scaled(const std::vector<float>& data, const std::vector<float>& w, std::size_t dim) {
  std::vector<float> out(data.size());
  for (std::size_t i = 0; i < data.size(); ++i) out[i] = data[i] * std::sqrt(w[i % dim]);
  return out;
}

std::vector<float> make_data(const Case& c, std::mt19937& rng) {
  std::normal_distribution<float> normal(0.0f, 1.0f);
  std::vector<float> data(c.n * c.dim);
  if (!c.clustered) {
    for (float& v : data) v = 9.81f * normal(rng);
    return data;
  }
  // a smooth random walk: each row a small step from the one before
  std::vector<float> x(c.dim, 0.0f);
  for (std::size_t r = 0; r < c.n; ++r) {
    for (std::size_t j = 0; j < c.dim; ++j) {
      x[j] = 0.98f * x[j] + 0.5f * normal(rng);
      data[r * c.dim + j] = x[j];
    }
  }
  return data;
}

void check_case(const Case& c, unsigned seed) {
  std::mt19937 rng(seed);
  const std::vector<float> data = make_data(c, rng);
  std::uniform_real_distribution<float> uw(0.5f, 3.0f);
  std::vector<float> w(c.dim);
  for (float& v : w) v = uw(rng);

  const KdTree ours(data.data(), c.n, c.dim, w);
  const std::vector<float> data_scaled = scaled(data, w, c.dim);
  const Rows rows{data_scaled, c.dim};
  NanoTree nano(static_cast<int>(c.dim), rows, nanoflann::KDTreeSingleIndexAdaptorParams(c.leaf));
  nano.buildIndex();

  std::normal_distribution<float> jitter(0.0f, 0.3f);
  std::uniform_int_distribution<std::size_t> pick(0, c.n - 1);
  std::vector<std::size_t> nano_idx(c.k);
  std::vector<float> nano_d2(c.k);
  std::vector<float> q(c.dim), qs(c.dim);
  for (int trial = 0; trial < 40; ++trial) {
    const std::size_t near = pick(rng);
    for (std::size_t j = 0; j < c.dim; ++j) {
      q[j] = data[near * c.dim + j] + jitter(rng);
      qs[j] = q[j] * std::sqrt(w[j]);
    }
    const std::vector<Hit> hits = ours.query(q.data(), c.k);
    ASSERT_EQ(hits.size(), c.k);
    nano.knnSearch(qs.data(), c.k, nano_idx.data(), nano_d2.data());

    // nanoflann returns its k hits sorted by distance: the j-th distances agree
    for (std::size_t j = 0; j < c.k; ++j) {
      const float theirs = std::sqrt(nano_d2[j]);
      EXPECT_NEAR(hits[j].distance, theirs, 1e-4f * (1.0f + theirs)) << "hit " << j << " trial " << trial;
    }
    // and so do the sets, below the k-th distance (ties at the k-th may split
    // either way, and rounding may reorder rows within 1e-4 of it)
    const float kth = hits.back().distance;
    std::vector<std::int64_t> a, b;
    for (const Hit& h : hits)
      if (h.distance < kth * (1.0f - 1e-4f)) a.push_back(h.index);
    for (std::size_t j = 0; j < c.k; ++j)
      if (std::sqrt(nano_d2[j]) < kth * (1.0f - 1e-4f)) b.push_back(static_cast<std::int64_t>(nano_idx[j]));
    std::sort(a.begin(), a.end());
    std::sort(b.begin(), b.end());
    EXPECT_EQ(a, b) << "trial " << trial;
  }
}

TEST(KdTreeAgainstNanoflann, RandomRows) { check_case({5000, 12, 16, 10, false}, 1); }

TEST(KdTreeAgainstNanoflann, RandomWalkRowsLargeK) { check_case({20000, 12, 256, 32, true}, 2); }

TEST(KdTreeAgainstNanoflann, HigherDimensionAsTheLowPassFeatures) { check_case({8000, 36, 64, 16, true}, 3); }

TEST(KdTreeAgainstNanoflann, KEqualsN) { check_case({300, 6, 300, 8, false}, 4); }

}  // namespace
