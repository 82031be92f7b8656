// Exact k-nearest-neighbour search over float32 feature rows with a k-d tree
// (the "numerical similarity" step of the online lazy neighbourhood graph).
//
// Metric. Weighted Euclidean distance
//     d(q, x) = sqrt( sum_i w_i (q_i - x_i)^2 )
// with one weight per dimension or one per sensor (a 3-column block). The
// tree stores the rows scaled by sqrt(w_i) (rounded to float) and scales each
// query the same way, so the reported distance is the plain Euclidean
// distance between the scaled vectors: NOT squared. Arithmetic, fixed so that
// a brute-force loop can reproduce it bit for bit:
//     s_i  = float(sqrt(float(w_i)))                   (per dimension)
//     x'_i = float(x_i * s_i),  q'_i = float(q_i * s_i)
//     d2   = sum over i = 0..D-1, in order, in double, of (double(q'_i) - double(x'_i))^2
//     distance = float(sqrt(d2))
//
// Order and ties. Hits are sorted by (distance, index) ascending, where
// distance is the reported float value. The k hits are exactly the first k
// rows of the whole database in that order, so ties (equal float distances,
// e.g. duplicate rows) are resolved by ascending row index, deterministically
// and identically to a brute-force scan, also at the k-th boundary.
//
// Threads. A built KdTree is immutable: query() and query_batch() are const
// and may be called from any number of threads at once.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace sparsemocap {

/// One search result: a row of the database and its distance to the query.
struct Hit {
  std::int64_t index;  ///< row index into the data given to the KdTree
  float distance;      ///< weighted Euclidean distance (not squared)

  friend bool operator==(const Hit& a, const Hit& b) {
    return a.index == b.index && a.distance == b.distance;
  }
  friend bool operator!=(const Hit& a, const Hit& b) { return !(a == b); }
};

class KdTree {
 public:
  /// Default maximum number of rows in a leaf of the tree.
  static constexpr std::size_t kDefaultLeafSize = 16;

  /// Build a tree over `n` rows of `dim` floats (row-major, `data[r*dim + c]`).
  /// The rows are copied (and scaled by the weights); `data` may be freed
  /// afterwards.
  ///
  /// `weights`: empty (all 1), one weight per dimension (`dim` values), or one
  /// per sensor (`dim / 3` values, each applied to a 3-column block; needs
  /// dim % 3 == 0). Weights must be finite and >= 0.
  ///
  /// Throws InvalidArgument for n == 0, dim == 0, n >= 2^32, a weight vector
  /// of another length, a negative or non-finite weight, a NaN or infinite
  /// value in the data (the message names the row and column), or
  /// leaf_size == 0.
  KdTree(const float* data, std::size_t n, std::size_t dim, std::vector<float> weights = {},
         std::size_t leaf_size = kDefaultLeafSize);
  ~KdTree();
  KdTree(KdTree&&) noexcept;
  KdTree& operator=(KdTree&&) noexcept;
  KdTree(const KdTree&) = delete;
  KdTree& operator=(const KdTree&) = delete;

  /// Number of rows.
  std::size_t size() const noexcept;
  /// Number of columns of a row (and of a query).
  std::size_t dim() const noexcept;
  /// Maximum rows per leaf the tree was built with.
  std::size_t leaf_size() const noexcept;
  /// The weight of each dimension (expanded from per-sensor weights).
  const std::vector<float>& weights() const noexcept;

  /// The k nearest rows of the query `q` (`dim()` floats, unscaled), sorted
  /// by (distance, index). Throws InvalidArgument when k == 0, k > size()
  /// (the search never returns fewer than k hits) or q holds NaN/inf.
  std::vector<Hit> query(const float* q, std::size_t k) const;

  /// As query(), writing into `out` (resized to k) to reuse its storage.
  void query(const float* q, std::size_t k, std::vector<Hit>& out) const;

  /// k nearest rows of each of `m` queries (row-major [m, dim]); the result
  /// is [m, k] row-major: hits of query i at [i*k, (i+1)*k). `threads` worker
  /// threads share the queries (0 = std::thread::hardware_concurrency()).
  /// Every query is validated before any search starts.
  std::vector<Hit> query_batch(const float* q, std::size_t m, std::size_t k,
                               unsigned threads = 1) const;

  /// As query_batch(), writing indices and distances into two caller-owned
  /// arrays of m*k elements each (the layout of the Python binding).
  void query_batch(const float* q, std::size_t m, std::size_t k, std::int64_t* indices,
                   float* distances, unsigned threads = 1) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sparsemocap
