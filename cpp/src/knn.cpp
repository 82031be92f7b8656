// Exact k-NN with nanoflann's k-d tree, a metric of our own (arithmetic fixed
// as documented in knn.hpp) and a result set of our own that makes ties
// deterministic.
//
// Why a result set of our own: nanoflann's KNNResultSet keeps the first k
// points it meets in tree order, and its leaf loop only admits a point whose
// distance is strictly below the current k-th one, so among rows at equal
// distance across the k-th boundary the survivors depend on the tree layout.
// RankedResultSet keeps the k smallest (float distance, row index) pairs in a
// bounded max-heap and reports to the tree, as its "worst distance", a
// squared bound that is slightly larger than any squared distance that rounds
// to the current k-th float distance. Every point that could still enter the
// top k by (distance, index) is therefore visited and compared exactly, and
// the result equals a brute-force scan.
#include "sparsemocap/knn.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <limits>
#include <mutex>
#include <sstream>
#include <string>
#include <system_error>
#include <thread>
#include <utility>

#include "nanoflann_compat.hpp"
#include "sparsemocap/errors.hpp"

namespace sparsemocap {
namespace {

namespace nf = detail::nf;
using nf::RowIndex;

/// Dataset adaptor over the owned, scaled rows.
struct RowSource {
  const float* data = nullptr;
  std::size_t n = 0;
  std::size_t dim = 0;

  const float* row(std::size_t i) const { return data + i * dim; }
  std::size_t kdtree_get_point_count() const { return n; }
  float kdtree_get_pt(std::size_t i, std::size_t d) const { return data[i * dim + d]; }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;
  }
};

/// Squared Euclidean distance, accumulated in double in column order.
double squared_distance(const float* a, const float* b, std::size_t dim) {
  double acc = 0.0;
  for (std::size_t i = 0; i < dim; ++i) {
    const double d = static_cast<double>(a[i]) - static_cast<double>(b[i]);
    acc += d * d;
  }
  return acc;
}

/// nanoflann metric concept: ElementType, DistanceType, evalMetric, accum_dist.
struct SquaredL2 {
  using ElementType = float;
  using DistanceType = double;

  const RowSource& source;
  explicit SquaredL2(const RowSource& s) : source(s) {}

  // The optional fourth argument is passed by some nanoflann versions.
  DistanceType evalMetric(const float* a, RowIndex b, std::size_t size,
                          DistanceType /*worst*/ = -1) const {
    return squared_distance(a, source.row(b), size);
  }
  template <class U, class V>
  DistanceType accum_dist(const U a, const V b, std::size_t) const {
    const double d = static_cast<double>(a) - static_cast<double>(b);
    return d * d;
  }
};

/// The reported distance of a squared distance.
inline float to_distance(double d2) { return static_cast<float>(std::sqrt(d2)); }

struct Entry {
  float key;
  RowIndex index;
};
inline bool ranks_before(const Entry& a, const Entry& b) {
  return a.key < b.key || (a.key == b.key && a.index < b.index);
}

/// k best (distance, index) pairs; see the file comment.
class RankedResultSet {
 public:
  using DistanceType = double;
  using IndexType = RowIndex;
  using CountType = std::size_t;

  RankedResultSet(std::size_t k, std::vector<Entry>& heap) : k_(k), heap_(heap) {
    heap_.clear();
    heap_.reserve(k);
  }

  std::size_t size() const { return heap_.size(); }
  bool empty() const { return heap_.empty(); }
  bool full() const { return heap_.size() == k_; }

  bool addPoint(double d2, RowIndex index) {
    // The leaf loop compares with the bound of the leaf's start; the bound
    // may have shrunk since. Beyond it the point cannot enter (no sqrt needed).
    if (d2 > bound_) return true;
    const Entry e{to_distance(d2), index};
    if (heap_.size() < k_) {
      heap_.push_back(e);
      std::push_heap(heap_.begin(), heap_.end(), ranks_before);
      if (full()) update_bound();
    } else if (ranks_before(e, heap_.front())) {
      std::pop_heap(heap_.begin(), heap_.end(), ranks_before);
      heap_.back() = e;
      std::push_heap(heap_.begin(), heap_.end(), ranks_before);
      update_bound();
    }
    return true;  // never stop the search early
  }

  double worstDist() const { return full() ? bound_ : std::numeric_limits<double>::max(); }

  /// Sort into ascending (distance, index) order. Idempotent. nanoflann
  /// >= 1.5.5 calls it at the end of findNeighbors when the search
  /// parameters ask for sorted results; we call it ourselves in any case.
  void sort() { std::sort(heap_.begin(), heap_.end(), ranks_before); }

 private:
  void update_bound() {
    // A squared distance whose float square root equals key is below the
    // square of the next float; the factor covers the rounding of the tree's
    // incremental lower bounds (relative error ~1e-15 in double).
    const float key = heap_.front().key;
    const double next = static_cast<double>(std::nextafter(key, std::numeric_limits<float>::infinity()));
    bound_ = next * next * (1.0 + 1e-9);
  }

  std::size_t k_;
  std::vector<Entry>& heap_;
  double bound_ = std::numeric_limits<double>::max();
};

using Index = nf::KdIndex<SquaredL2, RowSource>;

std::string describe_value(float v) {
  if (std::isnan(v)) return "NaN";
  return v > 0 ? "+inf" : "-inf";
}

}  // namespace

struct KdTree::Impl {
  std::vector<float> data;     // scaled rows, [n, dim]
  std::vector<float> weights;  // per dimension
  std::vector<float> scale;    // sqrt(weights), per dimension
  std::size_t leaf_size = 0;
  RowSource source;
  std::unique_ptr<Index> index;

  // Scale and check one query into `out` (dim floats).
  void prepare(const float* q, float* out, std::size_t query_row, bool batch) const {
    for (std::size_t c = 0; c < source.dim; ++c) {
      if (!std::isfinite(q[c])) {
        std::ostringstream msg;
        msg << "KdTree query";
        if (batch) msg << " row " << query_row;
        msg << " has " << describe_value(q[c]) << " in column " << c
            << "; queries must be finite";
        throw InvalidArgument(msg.str());
      }
      out[c] = q[c] * scale[c];
      if (!std::isfinite(out[c])) {
        std::ostringstream msg;
        msg << "KdTree query";
        if (batch) msg << " row " << query_row;
        msg << " column " << c << " overflows float32 after weighting";
        throw InvalidArgument(msg.str());
      }
    }
  }

  void check_k(std::size_t k) const {
    if (k == 0) throw InvalidArgument("KdTree query: k must be at least 1");
    if (k > source.n) {
      throw InvalidArgument("KdTree query: k = " + std::to_string(k) +
                            " is larger than the database (" + std::to_string(source.n) +
                            " rows)");
    }
  }

  // Search one prepared (scaled) query; leaves the sorted hits in heap.
  void search(const float* scaled, std::size_t k, std::vector<Entry>& heap) const {
    RankedResultSet result(k, heap);
    index->findNeighbors(result, scaled, nf::exact_search());
    result.sort();
  }
};

KdTree::KdTree(const float* data, std::size_t n, std::size_t dim, std::vector<float> weights,
               std::size_t leaf_size)
    : impl_(std::make_unique<Impl>()) {
  if (n == 0) throw InvalidArgument("KdTree: the database is empty (0 rows)");
  if (dim == 0) throw InvalidArgument("KdTree: rows must have at least one column (dim = 0)");
  if (data == nullptr) throw InvalidArgument("KdTree: data is a null pointer");
  if (leaf_size == 0) throw InvalidArgument("KdTree: leaf_size must be at least 1");
  if (n > static_cast<std::size_t>(std::numeric_limits<RowIndex>::max())) {
    throw InvalidArgument("KdTree: " + std::to_string(n) + " rows exceed the limit of 2^32 - 1");
  }
  if (dim > static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max())) {
    throw InvalidArgument("KdTree: dim = " + std::to_string(dim) + " is too large");
  }

  // Weights: none, per dimension, or per sensor (3-column block).
  std::vector<float> per_dim;
  if (weights.empty()) {
    per_dim.assign(dim, 1.0f);
  } else if (weights.size() == dim) {
    per_dim = std::move(weights);
  } else if (dim % 3 == 0 && weights.size() == dim / 3) {
    per_dim.resize(dim);
    for (std::size_t c = 0; c < dim; ++c) per_dim[c] = weights[c / 3];
  } else {
    std::string expected = std::to_string(dim);
    if (dim % 3 == 0) expected += " (one per column) or " + std::to_string(dim / 3) + " (one per sensor)";
    throw InvalidArgument("KdTree: " + std::to_string(weights.size()) + " weights given for " +
                          std::to_string(dim) + " columns; expected " + expected);
  }
  for (std::size_t c = 0; c < dim; ++c) {
    if (!std::isfinite(per_dim[c]) || per_dim[c] < 0.0f) {
      std::ostringstream msg;
      msg << "KdTree: weight of column " << c << " is " << per_dim[c]
          << "; weights must be finite and >= 0";
      throw InvalidArgument(msg.str());
    }
  }

  Impl& im = *impl_;
  im.weights = std::move(per_dim);
  im.scale.resize(dim);
  for (std::size_t c = 0; c < dim; ++c) im.scale[c] = std::sqrt(im.weights[c]);
  im.leaf_size = leaf_size;

  im.data.resize(n * dim);
  for (std::size_t r = 0; r < n; ++r) {
    const float* src = data + r * dim;
    float* dst = im.data.data() + r * dim;
    for (std::size_t c = 0; c < dim; ++c) {
      if (!std::isfinite(src[c])) {
        throw InvalidArgument("KdTree: data row " + std::to_string(r) + " has " +
                              describe_value(src[c]) + " in column " + std::to_string(c) +
                              "; the database must be finite");
      }
      dst[c] = src[c] * im.scale[c];
      if (!std::isfinite(dst[c])) {
        throw InvalidArgument("KdTree: data row " + std::to_string(r) + " column " +
                              std::to_string(c) + " overflows float32 after weighting");
      }
    }
  }
  im.source = RowSource{im.data.data(), n, dim};
  im.index = std::make_unique<Index>(static_cast<std::int32_t>(dim), im.source,
                                     nf::index_params(leaf_size));
}

KdTree::~KdTree() = default;
KdTree::KdTree(KdTree&&) noexcept = default;
KdTree& KdTree::operator=(KdTree&&) noexcept = default;

std::size_t KdTree::size() const noexcept { return impl_ ? impl_->source.n : 0; }
std::size_t KdTree::dim() const noexcept { return impl_ ? impl_->source.dim : 0; }
std::size_t KdTree::leaf_size() const noexcept { return impl_ ? impl_->leaf_size : 0; }
const std::vector<float>& KdTree::weights() const noexcept {
  static const std::vector<float> none;
  return impl_ ? impl_->weights : none;
}

std::vector<Hit> KdTree::query(const float* q, std::size_t k) const {
  std::vector<Hit> out;
  query(q, k, out);
  return out;
}

void KdTree::query(const float* q, std::size_t k, std::vector<Hit>& out) const {
  if (!impl_) throw InvalidArgument("KdTree: use of a moved-from tree");
  if (q == nullptr) throw InvalidArgument("KdTree query: null query pointer");
  const Impl& im = *impl_;
  im.check_k(k);
  std::vector<float> scaled(im.source.dim);
  im.prepare(q, scaled.data(), 0, false);
  std::vector<Entry> heap;
  im.search(scaled.data(), k, heap);
  out.resize(k);
  for (std::size_t i = 0; i < k; ++i) out[i] = Hit{static_cast<std::int64_t>(heap[i].index), heap[i].key};
}

std::vector<Hit> KdTree::query_batch(const float* q, std::size_t m, std::size_t k,
                                     unsigned threads) const {
  if (!impl_) throw InvalidArgument("KdTree: use of a moved-from tree");
  impl_->check_k(k);
  std::vector<std::int64_t> indices(m * k);
  std::vector<float> distances(m * k);
  query_batch(q, m, k, indices.data(), distances.data(), threads);
  std::vector<Hit> out(m * k);
  for (std::size_t i = 0; i < m * k; ++i) out[i] = Hit{indices[i], distances[i]};
  return out;
}

void KdTree::query_batch(const float* q, std::size_t m, std::size_t k, std::int64_t* indices,
                         float* distances, unsigned threads) const {
  if (!impl_) throw InvalidArgument("KdTree: use of a moved-from tree");
  const Impl& im = *impl_;
  im.check_k(k);
  if (m == 0) return;
  if (q == nullptr || indices == nullptr || distances == nullptr) {
    throw InvalidArgument("KdTree query_batch: null pointer");
  }
  const std::size_t dim = im.source.dim;

  // Validate and scale every query first: no search starts on bad input.
  std::vector<float> scaled(m * dim);
  for (std::size_t i = 0; i < m; ++i) im.prepare(q + i * dim, scaled.data() + i * dim, i, true);

  if (threads == 0) threads = std::max(1u, std::thread::hardware_concurrency());
  const std::size_t n_workers = std::min<std::size_t>(threads, m);

  constexpr std::size_t kChunk = 8;
  std::atomic<std::size_t> next{0};
  std::exception_ptr failure;
  std::mutex failure_mutex;

  auto work = [&]() {
    try {
      std::vector<Entry> heap;
      for (;;) {
        const std::size_t begin = next.fetch_add(kChunk);
        if (begin >= m) break;
        const std::size_t end = std::min(m, begin + kChunk);
        for (std::size_t i = begin; i < end; ++i) {
          im.search(scaled.data() + i * dim, k, heap);
          for (std::size_t j = 0; j < k; ++j) {
            indices[i * k + j] = static_cast<std::int64_t>(heap[j].index);
            distances[i * k + j] = heap[j].key;
          }
        }
      }
    } catch (...) {
      std::lock_guard<std::mutex> lock(failure_mutex);
      if (!failure) failure = std::current_exception();
      next.store(m);  // stop the other workers
    }
  };

  if (n_workers <= 1) {
    work();
  } else {
    std::vector<std::thread> pool;
    pool.reserve(n_workers - 1);
    for (std::size_t t = 1; t < n_workers; ++t) {
      try {
        pool.emplace_back(work);
      } catch (const std::system_error&) {
        break;  // could not start more threads: the started ones and this one do the work
      }
    }
    work();
    for (auto& th : pool) th.join();
  }
  if (failure) std::rethrow_exception(failure);
}

}  // namespace sparsemocap
