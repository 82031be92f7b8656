// KdTree against a brute-force scan written here from the arithmetic that
// knn.hpp documents; the two must agree bit for bit on indices and distances.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "sparsemocap/errors.hpp"
#include "sparsemocap/knn.hpp"

namespace {

using sparsemocap::Hit;
using sparsemocap::InvalidArgument;
using sparsemocap::KdTree;

std::vector<float> expand_weights(const std::vector<float>& w, std::size_t dim) {
  if (w.empty()) return std::vector<float>(dim, 1.0f);
  if (w.size() == dim) return w;
  std::vector<float> out(dim);
  for (std::size_t c = 0; c < dim; ++c) out[c] = w[c / 3];
  return out;
}

// Brute force per the documented arithmetic: scale by sqrtf(w), sum the
// squared float differences in column order in float, sqrtf, then rank by
// (distance, index).
std::vector<Hit> brute_force(const std::vector<float>& data, std::size_t dim,
                             const std::vector<float>& weights, const float* q, std::size_t k) {
  const std::vector<float> w = expand_weights(weights, dim);
  std::vector<float> s(dim), qs(dim);
  for (std::size_t c = 0; c < dim; ++c) {
    s[c] = std::sqrt(w[c]);
    qs[c] = q[c] * s[c];
  }
  const std::size_t n = data.size() / dim;
  std::vector<Hit> all(n);
  for (std::size_t r = 0; r < n; ++r) {
    float acc = 0.0f;
    for (std::size_t c = 0; c < dim; ++c) {
      const float x = data[r * dim + c] * s[c];
      const float d = x - qs[c];
      const float sq = d * d;  // two statements: no fused multiply-add
      acc += sq;
    }
    all[r] = Hit{static_cast<std::int64_t>(r), std::sqrt(acc)};
  }
  std::sort(all.begin(), all.end(), [](const Hit& a, const Hit& b) {
    return a.distance < b.distance || (a.distance == b.distance && a.index < b.index);
  });
  all.resize(k);
  return all;
}

std::vector<float> random_rows(std::size_t n, std::size_t dim, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.0f, 3.0f);
  std::vector<float> v(n * dim);
  for (auto& x : v) x = normal(rng);
  return v;
}

// Rows drawn from a few distinct prototypes, many exact duplicates, and
// coarse values (multiples of 0.5) so that distinct rows also tie often.
std::vector<float> rows_with_duplicates(std::size_t n, std::size_t dim, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> coarse(-3, 3);
  const std::size_t n_proto = 7;
  std::vector<float> proto(n_proto * dim);
  for (auto& x : proto) x = 0.5f * static_cast<float>(coarse(rng));
  std::uniform_int_distribution<std::size_t> pick(0, n_proto - 1);
  std::vector<float> v(n * dim);
  for (std::size_t r = 0; r < n; ++r) {
    const std::size_t p = pick(rng);
    std::copy(proto.begin() + static_cast<std::ptrdiff_t>(p * dim),
              proto.begin() + static_cast<std::ptrdiff_t>((p + 1) * dim),
              v.begin() + static_cast<std::ptrdiff_t>(r * dim));
  }
  return v;
}

void expect_equal_hits(const std::vector<Hit>& got, const std::vector<Hit>& want,
                       const std::string& where) {
  ASSERT_EQ(got.size(), want.size()) << where;
  for (std::size_t i = 0; i < got.size(); ++i) {
    ASSERT_EQ(got[i].index, want[i].index) << where << " rank " << i;
    ASSERT_EQ(got[i].distance, want[i].distance) << where << " rank " << i;
  }
}

struct Case {
  std::size_t n, dim, k;
  std::vector<float> weights;
  bool duplicates;
};

void check_tree(const Case& c, const std::vector<float>& data, const KdTree& tree, std::uint32_t seed);

// Every case is checked on an unrotated and a rotated tree (knn.hpp,
// "Rotation"): both must equal the brute force bit for bit.
void check_case(const Case& c, std::uint32_t seed, std::size_t leaf = KdTree::kDefaultLeafSize) {
  const auto data = c.duplicates ? rows_with_duplicates(c.n, c.dim, seed) : random_rows(c.n, c.dim, seed);
  for (const auto rotation : {KdTree::Rotation::kOff, KdTree::Rotation::kOn}) {
    KdTree tree(data.data(), c.n, c.dim, c.weights, leaf, rotation);
    ASSERT_EQ(tree.rotated(), rotation == KdTree::Rotation::kOn);
    check_tree(c, data, tree, seed);
  }
}

void check_tree(const Case& c, const std::vector<float>& data, const KdTree& tree, std::uint32_t seed) {
  ASSERT_EQ(tree.size(), c.n);
  ASSERT_EQ(tree.dim(), c.dim);
  // Queries: fresh random points, and database rows themselves (distance 0
  // and, with duplicates, many ties at 0).
  const std::size_t m = 12;
  auto queries = c.duplicates ? rows_with_duplicates(m, c.dim, seed + 1) : random_rows(m, c.dim, seed + 1);
  for (std::size_t i = 0; i < 4; ++i) {
    std::copy(data.begin() + static_cast<std::ptrdiff_t>(i * 37 % c.n * c.dim),
              data.begin() + static_cast<std::ptrdiff_t>((i * 37 % c.n + 1) * c.dim),
              queries.begin() + static_cast<std::ptrdiff_t>(i * c.dim));
  }
  for (std::size_t i = 0; i < m; ++i) {
    const float* q = queries.data() + i * c.dim;
    const std::string where = std::string(tree.rotated() ? "rotated " : "") + "n=" + std::to_string(c.n) +
                              " dim=" + std::to_string(c.dim) +
                              " k=" + std::to_string(c.k) + " w=" + std::to_string(c.weights.size()) +
                              (c.duplicates ? " dup" : "") + " query " + std::to_string(i);
    expect_equal_hits(tree.query(q, c.k), brute_force(data, c.dim, c.weights, q, c.k), where);
  }
  // The batch search gives the same hits as one query at a time.
  const auto batch = tree.query_batch(queries.data(), m, c.k, 3);
  for (std::size_t i = 0; i < m; ++i) {
    const std::vector<Hit> row(batch.begin() + static_cast<std::ptrdiff_t>(i * c.k),
                               batch.begin() + static_cast<std::ptrdiff_t>((i + 1) * c.k));
    expect_equal_hits(row, tree.query(queries.data() + i * c.dim, c.k), "batch row " + std::to_string(i));
  }
  // Warm starts change nothing: seeded with the previous query's hits, with
  // arbitrary rows (duplicates included), with every row; a session; a
  // warm-started batch.
  sparsemocap::KnnSession session(tree);
  const auto warm_batch = tree.query_batch(queries.data(), m, c.k, 2, true);
  std::vector<Hit> previous;
  std::mt19937 rng(seed + 7);
  std::uniform_int_distribution<std::int64_t> any_row(0, static_cast<std::int64_t>(c.n) - 1);
  std::vector<std::int64_t> every_row(c.n);
  for (std::size_t r = 0; r < c.n; ++r) every_row[r] = static_cast<std::int64_t>(r);
  for (std::size_t i = 0; i < m; ++i) {
    const float* q = queries.data() + i * c.dim;
    const std::vector<Hit> plain = tree.query(q, c.k);
    const std::string where = "warm start, query " + std::to_string(i);
    std::vector<std::int64_t> seeds;
    for (const Hit& h : previous) seeds.push_back(h.index);
    std::vector<Hit> got;
    tree.query(q, c.k, got, seeds.data(), seeds.size());
    expect_equal_hits(got, plain, where + " (previous hits)");
    std::vector<std::int64_t> random_seeds(2 * c.k + 3);
    for (auto& r : random_seeds) r = any_row(rng);
    tree.query(q, c.k, got, random_seeds.data(), random_seeds.size());
    expect_equal_hits(got, plain, where + " (random rows)");
    tree.query(q, c.k, got, every_row.data(), every_row.size());
    expect_equal_hits(got, plain, where + " (every row)");
    expect_equal_hits(session.query(q, c.k), plain, where + " (session)");
    const std::vector<Hit> row(warm_batch.begin() + static_cast<std::ptrdiff_t>(i * c.k),
                               warm_batch.begin() + static_cast<std::ptrdiff_t>((i + 1) * c.k));
    expect_equal_hits(row, plain, where + " (batch)");
    previous = plain;
  }
}

TEST(KdTree, EqualsBruteForceOnRandomData) {
  std::uint32_t seed = 1;
  for (std::size_t dim : {3u, 6u, 9u, 12u, 15u, 18u, 21u, 36u, 54u}) {
    for (std::size_t k : {1u, 16u, 256u}) {
      check_case({3000, dim, k, {}, false}, seed++);
    }
  }
}

TEST(KdTree, EqualsBruteForceWithSensorWeights) {
  std::uint32_t seed = 100;
  for (std::size_t dim : {3u, 12u, 21u}) {
    std::vector<float> w(dim / 3);
    for (std::size_t s = 0; s < w.size(); ++s) w[s] = 0.25f + 0.7f * static_cast<float>(s);
    if (w.size() > 1) w[1] = 0.0f;  // a sensor can be switched off
    for (std::size_t k : {1u, 16u, 256u}) check_case({2000, dim, k, w, false}, seed++);
  }
}

TEST(KdTree, EqualsBruteForceWithColumnWeights) {
  std::vector<float> w(12);
  for (std::size_t c = 0; c < 12; ++c) w[c] = 0.1f * static_cast<float>(c + 1);
  check_case({2000, 12, 16, w, false}, 7);
  check_case({2000, 12, 256, w, true}, 8);
}

TEST(KdTree, EqualsBruteForceOnDuplicatesAndTies) {
  std::uint32_t seed = 200;
  for (std::size_t dim : {3u, 12u, 21u}) {
    for (std::size_t k : {1u, 16u, 256u}) {
      check_case({2000, dim, k, {}, true}, seed++);
      std::vector<float> w = {1.0f, 2.0f, 0.5f, 3.0f, 1.0f, 1.0f, 1.0f};
      w.resize(dim / 3);
      check_case({2000, dim, k, w, true}, seed++);
    }
  }
}

TEST(KdTree, AllRowsIdenticalGivesLowestIndices) {
  const std::size_t n = 1000, dim = 6;
  std::vector<float> data(n * dim, 1.5f);
  for (std::size_t leaf : {1u, 4u, 16u, 200u}) {
    KdTree tree(data.data(), n, dim, {}, leaf);
    const std::vector<float> q(dim, 1.5f);
    const auto hits = tree.query(q.data(), 300);
    for (std::size_t i = 0; i < hits.size(); ++i) {
      EXPECT_EQ(hits[i].index, static_cast<std::int64_t>(i));
      EXPECT_EQ(hits[i].distance, 0.0f);
    }
  }
}

TEST(KdTree, SmallLeavesAndKEqualsN) {
  check_case({300, 9, 300, {}, false}, 300, 1);
  check_case({300, 9, 300, {}, true}, 301, 2);
  check_case({1, 3, 1, {}, false}, 302);
}

TEST(KdTree, DistanceIsPlainWeightedEuclidean) {
  const std::vector<float> data = {0, 0, 0, 0, 0, 0, 3, 0, 0, 0, 4, 0};  // 2 rows, 6 columns
  KdTree tree(data.data(), 2, 6, {4.0f, 1.0f});                       // per sensor
  const std::vector<float> q = {0, 0, 0, 0, 0, 0};
  const auto hits = tree.query(q.data(), 2);
  EXPECT_EQ(hits[0].index, 0);
  EXPECT_EQ(hits[0].distance, 0.0f);
  EXPECT_EQ(hits[1].index, 1);
  EXPECT_FLOAT_EQ(hits[1].distance, std::sqrt(4.0f * 9.0f + 16.0f));
  EXPECT_EQ(tree.weights(), (std::vector<float>{4, 4, 4, 1, 1, 1}));
}

TEST(KdTree, ConcurrentQueriesAreIdentical) {
  const std::size_t n = 20000, dim = 12, k = 64, m = 64;
  const auto data = rows_with_duplicates(n, dim, 400);
  const auto noise = random_rows(n, dim, 401);
  std::vector<float> mixed(data);
  for (std::size_t i = 0; i < mixed.size(); i += 2) mixed[i] += 0.01f * noise[i];
  KdTree tree(mixed.data(), n, dim, {1, 2, 3, 4});
  const auto queries = random_rows(m, dim, 402);
  const auto reference = tree.query_batch(queries.data(), m, k, 1);

  const unsigned n_threads = 8;
  std::vector<std::vector<Hit>> results(n_threads);
  std::vector<std::thread> pool;
  for (unsigned t = 0; t < n_threads; ++t) {
    pool.emplace_back([&, t] {
      std::vector<Hit> out;
      for (int rep = 0; rep < 3; ++rep) {
        for (std::size_t i = 0; i < m; ++i) {
          tree.query(queries.data() + i * dim, k, out);
          results[t].insert(results[t].end(), out.begin(), out.end());
        }
      }
    });
  }
  for (auto& th : pool) th.join();
  for (unsigned t = 0; t < n_threads; ++t) {
    ASSERT_EQ(results[t].size(), 3 * m * k);
    for (std::size_t i = 0; i < results[t].size(); ++i) {
      ASSERT_EQ(results[t][i], reference[i % (m * k)]) << "thread " << t << " item " << i;
    }
  }
  // query_batch with many workers (and more workers than queries).
  EXPECT_EQ(tree.query_batch(queries.data(), m, k, 7), reference);
  EXPECT_EQ(tree.query_batch(queries.data(), m, k, 0), reference);
  EXPECT_EQ(tree.query_batch(queries.data(), 3, k, 16),
            std::vector<Hit>(reference.begin(), reference.begin() + 3 * k));
}

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  return "(no InvalidArgument thrown)";
}

TEST(KdTree, RefusesBadInput) {
  const auto data = random_rows(10, 6, 500);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();

  EXPECT_NE(error_of([&] { KdTree(data.data(), 0, 6); }).find("empty"), std::string::npos);
  EXPECT_NE(error_of([&] { KdTree(data.data(), 10, 0); }).find("dim = 0"), std::string::npos);
  EXPECT_NE(error_of([&] { KdTree(data.data(), 10, 6, {1, 2, 3}); }).find("3 weights"), std::string::npos);
  EXPECT_NE(error_of([&] { KdTree(data.data(), 10, 6, {1, -2}); }).find("weight"), std::string::npos);
  EXPECT_NE(error_of([&] { KdTree(data.data(), 10, 6, {1, nan}); }).find("weight"), std::string::npos);
  EXPECT_NE(error_of([&] { KdTree(data.data(), 10, 6, {}, 0); }).find("leaf_size"), std::string::npos);
  auto bad = data;
  bad[4 * 6 + 2] = nan;
  EXPECT_NE(error_of([&] { KdTree(bad.data(), 10, 6); }).find("row 4 has NaN in column 2"), std::string::npos);
  bad[4 * 6 + 2] = -inf;
  EXPECT_NE(error_of([&] { KdTree(bad.data(), 10, 6); }).find("-inf"), std::string::npos);

  KdTree tree(data.data(), 10, 6);
  std::vector<float> q(6, 0.0f);
  EXPECT_NE(error_of([&] { tree.query(q.data(), 0); }).find("k must be at least 1"), std::string::npos);
  EXPECT_NE(error_of([&] { tree.query(q.data(), 11); }).find("larger than the database (10 rows)"),
            std::string::npos);
  EXPECT_EQ(tree.query(q.data(), 10).size(), 10u);
  q[3] = nan;
  EXPECT_NE(error_of([&] { tree.query(q.data(), 1); }).find("NaN in column 3"), std::string::npos);
  std::vector<float> qs(3 * 6, 0.0f);
  qs[2 * 6 + 5] = inf;
  EXPECT_NE(error_of([&] { tree.query_batch(qs.data(), 3, 2); }).find("row 2 has +inf in column 5"),
            std::string::npos);
  EXPECT_TRUE(tree.query_batch(qs.data(), 0, 2).empty());
  // Every InvalidArgument is a sparsemocap::Error and a std::runtime_error.
  EXPECT_THROW(tree.query(q.data(), 1), sparsemocap::Error);
  EXPECT_THROW(tree.query(q.data(), 1), std::runtime_error);
}

// Features as the Reconstructor searches them: a smooth signal and two causal
// low-passes of it (strongly correlated columns), on a coarse grid (many exact
// ties), plus duplicates; with `offset`, runs of 64 rows alternate between
// +offset and -offset, so the rows spread far from their mean and the
// rotation's rounding (relative to |x - mean|) is large against the neighbour
// distances: without its margin in Thresholds, this test fails.
std::vector<float> lowpass_rows(std::size_t n, std::size_t base_dim, float offset, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> step(0.0f, 1.0f);
  const std::size_t dim = 3 * base_dim;
  std::vector<float> v(n * dim);
  std::vector<double> x(base_dim, 0.0), l1(base_dim, 0.0), l2(base_dim, 0.0);
  for (std::size_t r = 0; r < n; ++r) {
    if (r % 97 == 5) {  // an exact duplicate of an earlier row
      std::copy_n(v.begin() + static_cast<std::ptrdiff_t>((r / 2) * dim), dim,
                  v.begin() + static_cast<std::ptrdiff_t>(r * dim));
      continue;
    }
    for (std::size_t i = 0; i < base_dim; ++i) {
      x[i] = 0.9 * x[i] + step(rng);
      l1[i] += 0.3 * (x[i] - l1[i]);
      l2[i] += 0.1 * (x[i] - l2[i]);
      const double cols[3] = {x[i], l1[i], l2[i]};
      for (std::size_t g = 0; g < 3; ++g)
        v[r * dim + g * base_dim + i] =
            ((r / 64) % 2 == 0 ? offset : -offset) + std::round(8.0f * static_cast<float>(cols[g])) / 8.0f;
    }
  }
  return v;
}

TEST(KdTree, RotatedEqualsBruteForceOnCorrelatedFeatures) {
  std::uint32_t seed = 900;
  for (std::size_t base_dim : {1u, 4u, 12u, 18u}) {
    for (float offset : {0.0f, 1000.0f, 8000.0f}) {
      const std::size_t n = 2500, dim = 3 * base_dim;
      const auto data = lowpass_rows(n + 20, base_dim, offset, seed++);
      const std::vector<float> rows(data.begin(), data.begin() + static_cast<std::ptrdiff_t>(n * dim));
      std::vector<float> w(dim / 3, 1.0f);
      w[0] = 2.0f;
      for (std::size_t leaf : {1u, 8u, 32u}) {
        const KdTree tree(rows.data(), n, dim, w, leaf, KdTree::Rotation::kOn);
        ASSERT_TRUE(tree.rotated());
        sparsemocap::KnnSession session(tree);
        // Queries: the 20 rows after the database (a continuation of the
        // stream) and database rows themselves (distance 0, duplicates).
        for (std::size_t i = 0; i < 30; ++i) {
          const float* q = i < 20 ? data.data() + (n + i) * dim : rows.data() + (i * 211 % n) * dim;
          for (std::size_t k : {1u, 17u, 256u}) {
            const std::string where = "base_dim " + std::to_string(base_dim) + " offset " +
                                      std::to_string(offset) + " leaf " + std::to_string(leaf) + " query " +
                                      std::to_string(i) + " k " + std::to_string(k);
            const auto want = brute_force(rows, dim, w, q, k);
            expect_equal_hits(tree.query(q, k), want, where);
            if (k == 17) expect_equal_hits(session.query(q, k), want, where + " (session)");
          }
        }
      }
    }
  }
}

TEST(KdTree, AutoRotationFollowsTheDimension) {
  const auto small = random_rows(200, KdTree::kAutoRotateMinDim - 1, 5);
  const auto large = random_rows(200, KdTree::kAutoRotateMinDim, 6);
  EXPECT_FALSE(KdTree(small.data(), 200, KdTree::kAutoRotateMinDim - 1).rotated());
  EXPECT_TRUE(KdTree(large.data(), 200, KdTree::kAutoRotateMinDim).rotated());
  EXPECT_FALSE(KdTree(large.data(), 200, KdTree::kAutoRotateMinDim, {}, 32, KdTree::Rotation::kOff).rotated());
}

TEST(KdTree, EqualsBruteForceAtEveryLeafSize) {
  std::uint32_t seed = 700;
  for (std::size_t leaf : {1u, 3u, 7u, 8u, 9u, 16u, 24u, 33u, 64u}) {
    check_case({1500, 12, 40, {1, 2, 0.5f, 3}, false}, seed++, leaf);
    check_case({1500, 6, 100, {}, true}, seed++, leaf);
  }
}

// A smooth stream of readings (a random walk near the data), as the online
// reconstruction queries: the session's warm-started results equal the plain
// query's at every frame, for several leaf sizes, on rows with many ties too.
TEST(KnnSession, StreamEqualsPlainQuery) {
  for (bool duplicates : {false, true}) {
    for (std::size_t leaf : {4u, 16u, 32u}) {
      const std::size_t n = 5000, dim = 12;
      const auto data = duplicates ? rows_with_duplicates(n, dim, 800) : random_rows(n, dim, 800);
      KdTree tree(data.data(), n, dim, {1.0f, 0.5f, 2.0f, 1.0f}, leaf);
      sparsemocap::KnnSession session(tree);
      std::mt19937 rng(801);
      std::normal_distribution<float> step(0.0f, duplicates ? 0.0f : 0.2f);
      std::vector<float> q(data.begin(), data.begin() + dim);
      std::vector<Hit> warm, plain;
      for (int frame = 0; frame < 150; ++frame) {
        for (auto& x : q) x += step(rng);
        if (frame == 75) session.reset();
        const std::size_t k = frame < 100 ? 64 : 7;  // k may change between frames
        session.query(q.data(), k, warm);
        tree.query(q.data(), k, plain);
        expect_equal_hits(warm, plain, "frame " + std::to_string(frame) + " leaf " + std::to_string(leaf));
      }
    }
  }
}

TEST(KnnSession, RefusesBadSeeds) {
  const auto data = random_rows(10, 3, 900);
  KdTree tree(data.data(), 10, 3);
  const std::vector<float> q(3, 0.0f);
  std::vector<Hit> out;
  const std::vector<std::int64_t> bad = {0, 10};
  EXPECT_NE(error_of([&] { tree.query(q.data(), 2, out, bad.data(), bad.size()); }).find("seed index 10"),
            std::string::npos);
  const std::vector<std::int64_t> negative = {-1};
  EXPECT_NE(error_of([&] { tree.query(q.data(), 2, out, negative.data(), 1); }).find("out of range"),
            std::string::npos);
}

TEST(KdTree, MovedTreeStillWorks) {
  const auto data = random_rows(100, 3, 600);
  KdTree a(data.data(), 100, 3);
  const std::vector<float> q = {0.1f, 0.2f, 0.3f};
  const auto before = a.query(q.data(), 5);
  KdTree b(std::move(a));
  EXPECT_EQ(b.query(q.data(), 5), before);
  EXPECT_EQ(b.size(), 100u);
}

}  // namespace

// SearchWork's breakdown adds up to its units, and the kernel's stages lie
// between one and ceil(dim / 8) per kernel run (the early exit stops a run
// after any stage; a run in full has ceil(dim / 8)).
TEST(KdTree, SearchWorkBreakdownAddsUp) {
  std::uint32_t seed = 1300;
  for (const auto rotation : {KdTree::Rotation::kOff, KdTree::Rotation::kOn}) {
    const std::size_t n = 5000, dim = 21, k = 32;
    const auto data = random_rows(n, dim, seed++);
    const KdTree tree(data.data(), n, dim, {}, 16, rotation);
    const auto queries = random_rows(8, dim, seed++);
    for (std::size_t i = 0; i < 8; ++i) {
      const std::string where = std::string(tree.rotated() ? "rotated" : "plain") + " query " + std::to_string(i);
      std::vector<Hit> got;
      const sparsemocap::SearchWork w = tree.query_bounded(queries.data() + i * dim, k, got, 0);
      EXPECT_EQ(w.units, w.nodes + w.stages + w.offers) << where;
      EXPECT_GE(w.stages, w.kernel_runs) << where;
      EXPECT_LE(w.stages, w.kernel_runs * ((dim + 7) / 8)) << where;
      EXPECT_GT(w.kernel_runs, 0u) << where;
      EXPECT_LE(w.leaves, w.nodes) << where;
      EXPECT_GE(w.offers, k) << where;  // k rows at least were offered to fill the result set
    }
  }
}

// query_bounded (knn.hpp, "Budget"): no budget or one the search does not
// reach gives query()'s hits; a small budget stops the search with k
// distinct, correctly measured hits; a larger budget scans a superset of the
// leaves (the traversal is the same, only cut later), so its k-th distance is
// never larger.
TEST(KdTree, BoundedQueryIsExactUnlessCutAndMonotoneInTheBudget) {
  std::uint32_t seed = 1200;
  for (const auto rotation : {KdTree::Rotation::kOff, KdTree::Rotation::kOn}) {
    const std::size_t n = 6000, dim = 18, k = 64;
    const auto data = random_rows(n, dim, seed++);
    const std::vector<float> w(dim / 3, 1.5f);
    const KdTree tree(data.data(), n, dim, w, 16, rotation);
    const auto queries = random_rows(10, dim, seed++);
    for (std::size_t i = 0; i < 10; ++i) {
      const float* q = queries.data() + i * dim;
      const std::string where = std::string(tree.rotated() ? "rotated" : "plain") + " query " + std::to_string(i);
      const auto want = brute_force(data, dim, w, q, k);
      std::vector<Hit> got;
      const sparsemocap::SearchWork full = tree.query_bounded(q, k, got, 0);
      EXPECT_TRUE(full.complete) << where;
      expect_equal_hits(got, want, where + " (no budget)");
      const sparsemocap::SearchWork again = tree.query_bounded(q, k, got, full.units + 1);
      EXPECT_TRUE(again.complete) << where;
      EXPECT_EQ(again.units, full.units) << where;
      expect_equal_hits(got, want, where + " (budget not reached)");

      float previous_kth = std::numeric_limits<float>::infinity();
      bool any_cut = false;
      for (std::size_t budget : {std::size_t{1}, full.units / 20, full.units / 5, full.units / 2}) {
        if (budget == 0) continue;
        const sparsemocap::SearchWork cut = tree.query_bounded(q, k, got, budget);
        any_cut = any_cut || !cut.complete;
        ASSERT_EQ(got.size(), k) << where;
        EXPECT_LE(cut.units, full.units) << where;
        // Every hit is a distinct row at its true distance, in (distance, index) order.
        std::vector<std::int64_t> rows;
        for (std::size_t r = 0; r < k; ++r) {
          const auto one = brute_force(std::vector<float>(data.begin() + got[r].index * dim,
                                                          data.begin() + (got[r].index + 1) * dim),
                                       dim, w, q, 1);
          EXPECT_EQ(got[r].distance, one[0].distance) << where << " rank " << r;
          if (r > 0) {
            EXPECT_TRUE(got[r - 1].distance < got[r].distance ||
                        (got[r - 1].distance == got[r].distance && got[r - 1].index < got[r].index))
                << where << " rank " << r;
          }
          rows.push_back(got[r].index);
        }
        std::sort(rows.begin(), rows.end());
        EXPECT_EQ(std::unique(rows.begin(), rows.end()), rows.end()) << where;
        EXPECT_LE(got[k - 1].distance, previous_kth) << where << " budget " << budget;
        EXPECT_GE(got[k - 1].distance, want[k - 1].distance) << where;
        previous_kth = got[k - 1].distance;
      }
      EXPECT_TRUE(any_cut) << where << ": a budget of 1 must stop the search";
    }
  }
}

// Regression (hypothesis found it): a query a few subnormals from two equal
// rows computes d2 = 0 in float while the cell bound in double is ~1e-89; a
// warm start's cap of distance 0 then pruned every cell and the session
// returned a duplicate row. The cell bound now allows for float underflow.
TEST(KnnSession, SubnormalStepsFromEqualRows) {
  const std::vector<float> rows(2 * 3, 0.0f);
  for (std::size_t leaf : {1u, 2u, 40u}) {
    const KdTree tree(rows.data(), 2, 3, {}, leaf, KdTree::Rotation::kOff);
    sparsemocap::KnnSession session(tree);
    for (int t = 1; t <= 12; ++t) {
      const float step = 1e-45f * static_cast<float>(t);
      const float q[3] = {step, step, step};
      const std::string where = "leaf " + std::to_string(leaf) + " step " + std::to_string(t);
      expect_equal_hits(session.query(q, 2), brute_force(rows, 3, {}, q, 2), where);
    }
  }
}
