// Exact k-nearest-neighbour search over float32 feature rows with a k-d tree
// (the "numerical similarity" step of the online lazy neighbourhood graph).
//
// Metric. Weighted Euclidean distance
//     d(q, x) = sqrt( sum_i w_i (q_i - x_i)^2 )
// with one weight per dimension or one per sensor (a 3-column block). The
// tree stores the rows scaled by sqrt(w_i) (rounded to float; the weights are
// folded into the rows once, at build) and scales each query the same way, so
// the reported distance is the plain Euclidean distance between the scaled
// vectors: NOT squared. Arithmetic, fixed so that a brute-force loop can
// reproduce it bit for bit (all in float32, no fused multiply-add):
//     s_i  = sqrtf(w_i)                                 (per dimension)
//     x'_i = x_i * s_i,  q'_i = q_i * s_i
//     t_i  = x'_i - q'_i;   d2 = ((t_0*t_0 + t_1*t_1) + t_2*t_2) + ...   (i = 0..D-1 in order, from 0.0f)
//     distance = sqrtf(d2)
// Squared distances above FLT_MAX (coordinates beyond ~1e18 apart) are +inf.
//
// Order and ties. Hits are sorted by (distance, index) ascending, where
// distance is the reported float value. The k hits are exactly the first k
// rows of the whole database in that order, so ties (equal float distances,
// e.g. duplicate rows) are resolved by ascending row index, deterministically
// and identically to a brute-force scan, also at the k-th boundary.
//
// Rotation. The tree may search an orthonormal rotation of the scaled rows
// (their principal axes, found at build), which makes axis-aligned cells fit
// correlated features (a reading and its low-passes) far better. Rotation
// changes only which rows are compared, never a reported distance or the
// order: a row is pruned in the rotated space only when its rotated distance
// exceeds the k-th distance by more than every rounding of the rotation can
// account for, and the distance of every row that is not pruned is computed
// in the original scaled space with the arithmetic above.
//
// Warm start. A query may be given seed rows (any rows; typically the previous
// frame's hits, whose distances to the new reading bound the new k-th
// distance from above, so the search prunes most of the tree at once). Seeds
// change only the work, never the result: it is the same k hits, ties
// included. KnnSession keeps the previous hits and seeds every query with them.
//
// Budget. query_bounded() may stop early: the search counts its work (nodes
// reached, stages of the distance kernel run — 8 columns of a block of 8
// rows, so a block that the early exit drops after its first stage costs 1
// and one run in full ceil(dim / 8) — and rows offered to the result set: a
// deterministic count that tracks its time) and, once that reaches the budget
// and k hits are held, visits no further leaf. Its hits are then exactly the k nearest of the rows in the
// leaves it scanned (nearest cells first, depth first), in the same order and
// with the same distances as above, but rows of unvisited leaves may be
// nearer: an approximate search whose cost is bounded. A budget of 0, or one
// the search does not reach, gives exactly query()'s hits.
//
// Threads. A built KdTree is immutable: query() and query_batch() are const
// and may be called from any number of threads at once.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace sparsemocap {

struct SearchScratch;  // per-search buffers (private to knn.cpp)
class KnnSession;

/// One search result: a row of the database and its distance to the query.
struct Hit {
  std::int64_t index;  ///< row index into the data given to the KdTree
  float distance;      ///< weighted Euclidean distance (not squared)

  friend bool operator==(const Hit& a, const Hit& b) {
    return a.index == b.index && a.distance == b.distance;
  }
  friend bool operator!=(const Hit& a, const Hit& b) { return !(a == b); }
};

/// What one search did (KdTree::query_bounded).
struct SearchWork {
  /// Nodes reached + stages of the distance kernel run (8 columns of a block
  /// of 8 rows each; a block that the early exit drops after one stage costs
  /// one) + rows offered. Counting stages rather than whole kernel runs
  /// follows the time: bench/bench_work_units.py fits both against it.
  std::size_t units = 0;
  bool complete = true;   ///< false: the budget stopped it (approximate hits)
  // The breakdown (units = nodes + stages + offers) and what else was done:
  std::size_t nodes = 0;        ///< tree nodes reached, leaves included
  std::size_t stages = 0;       ///< stages of the distance kernel
  std::size_t offers = 0;       ///< rows offered to the result set
  std::size_t leaves = 0;       ///< leaf boxes tested
  std::size_t kernel_runs = 0;  ///< blocks put through the kernel (twice in a rotated tree when the first test passes)
};

class KdTree {
 public:
  /// Default maximum number of rows in a leaf of the tree.
  static constexpr std::size_t kDefaultLeafSize = 96;

  /// Whether the tree searches a rotation of the rows (see "Rotation").
  /// kAuto: rotate when dim >= kAutoRotateMinDim.
  enum class Rotation { kAuto, kOff, kOn };
  static constexpr std::size_t kAutoRotateMinDim = 13;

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
         std::size_t leaf_size = kDefaultLeafSize, Rotation rotation = Rotation::kAuto);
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
  /// Whether the tree searches a rotation of the rows (Rotation, resolved).
  bool rotated() const noexcept;

  /// The k nearest rows of the query `q` (`dim()` floats, unscaled), sorted
  /// by (distance, index). Throws InvalidArgument when k == 0, k > size()
  /// (the search never returns fewer than k hits) or q holds NaN/inf.
  std::vector<Hit> query(const float* q, std::size_t k) const;

  /// As query(), writing into `out` (resized to k) to reuse its storage.
  void query(const float* q, std::size_t k, std::vector<Hit>& out) const;

  /// As query(), with a warm start from `n_seed` seed rows (indices into the
  /// data; duplicates allowed, any count): the search starts from their
  /// distances to `q` and returns exactly what query(q, k, out) returns.
  /// Throws InvalidArgument for a seed index outside [0, size()).
  void query(const float* q, std::size_t k, std::vector<Hit>& out, const std::int64_t* seed_indices,
             std::size_t n_seed) const;

  /// As query(q, k, out), stopping once `max_work` work units are spent and
  /// k hits are held (see "Budget"; 0 = no budget: exact). Returns what the
  /// search did: whether it completed (then the hits are query()'s exactly)
  /// and its work, e.g. to set later budgets from a stream's typical work.
  SearchWork query_bounded(const float* q, std::size_t k, std::vector<Hit>& out, std::size_t max_work) const;

  /// k nearest rows of each of `m` queries (row-major [m, dim]); the result
  /// is [m, k] row-major: hits of query i at [i*k, (i+1)*k). `threads` worker
  /// threads share the queries (0 = std::thread::hardware_concurrency()).
  /// Every query is validated before any search starts. `warm_start`: the
  /// queries are consecutive frames of a stream; each is seeded with the hits
  /// of the query before it (same results, less work on such streams).
  std::vector<Hit> query_batch(const float* q, std::size_t m, std::size_t k, unsigned threads = 1,
                               bool warm_start = false) const;

  /// As query_batch(), writing indices and distances into two caller-owned
  /// arrays of m*k elements each (the layout of the Python binding).
  void query_batch(const float* q, std::size_t m, std::size_t k, std::int64_t* indices, float* distances,
                   unsigned threads = 1, bool warm_start = false) const;

  struct Impl;  ///< opaque (defined in knn.cpp)

 private:
  friend class KnnSession;
  void query_with(const float* q, std::size_t k, std::vector<Hit>& out, const std::int64_t* seed_indices,
                  std::size_t n_seed, bool distinct_seeds, SearchScratch& scratch, std::size_t max_work = 0) const;
  std::unique_ptr<Impl> impl_;
};

/// Online search of one stream of readings: every query is warm-started from
/// the previous query's hits (see "Warm start" above), and the buffers are
/// reused. Results equal KdTree::query exactly. The tree must outlive the
/// session. One session per stream and per thread (not thread-safe); many
/// sessions may share one tree.
class KnnSession {
 public:
  explicit KnnSession(const KdTree& tree);
  ~KnnSession();
  KnnSession(KnnSession&&) noexcept;
  KnnSession& operator=(KnnSession&&) noexcept;
  KnnSession(const KnnSession&) = delete;
  KnnSession& operator=(const KnnSession&) = delete;

  /// The k nearest rows of `q`, as KdTree::query(q, k, out).
  void query(const float* q, std::size_t k, std::vector<Hit>& out);
  std::vector<Hit> query(const float* q, std::size_t k);

  /// Forget the previous hits (e.g. at a cut in the stream); the next query
  /// starts cold. Never needed for correctness.
  void reset() noexcept;

  const KdTree& tree() const noexcept { return *tree_; }

 private:
  const KdTree* tree_;
  std::unique_ptr<SearchScratch> scratch_;
  std::vector<Hit> previous_;
  std::vector<std::int64_t> seeds_;
};

}  // namespace sparsemocap
