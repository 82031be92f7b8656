// The k-d tree's search and its block kernels (included by knn.cpp, once per
// instruction set: SPARSEMOCAP_KNN_NS names the namespace, SPARSEMOCAP_KNN_WIDTH
// the floats per register, 4 (SSE2/NEON) or 8 (AVX2)). A block is kLanes = 8
// rows: two registers of 4 or one of 8. Per lane the operations are the same
// in every width (IEEE float, no FMA), so the sums are the same floats.
// No lambdas here: under `#pragma clang attribute` they would not be compiled
// for the target.
namespace SPARSEMOCAP_KNN_NS {

#if defined(__GNUC__) || defined(__clang__)
#ifndef SPARSEMOCAP_KNN_INLINE
#define SPARSEMOCAP_KNN_INLINE inline __attribute__((always_inline))  // hot helpers: never a call
#endif
constexpr std::size_t kW = SPARSEMOCAP_KNN_WIDTH;
typedef float VF __attribute__((vector_size(4 * SPARSEMOCAP_KNN_WIDTH)));
typedef std::int32_t VI __attribute__((vector_size(4 * SPARSEMOCAP_KNN_WIDTH)));
constexpr std::size_t kRegs = kLanes / kW;  // registers per block column
static_assert(kLanes % kW == 0 && kBroadcast >= kW, "a block column is whole registers");

SPARSEMOCAP_KNN_INLINE VF load(const float* p) {
  VF v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
SPARSEMOCAP_KNN_INLINE VF splat(float x) { return VF{} + x; }
#if defined(__x86_64__) && SPARSEMOCAP_KNN_WIDTH == 8
SPARSEMOCAP_KNN_INLINE bool any_lane(const VI& pass) { return _mm256_movemask_ps(reinterpret_cast<__m256>(pass)) != 0; }
SPARSEMOCAP_KNN_INLINE float lane_sum(const VF& v) {  // pruning bounds only: any order will do
  __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  s = _mm_add_ps(s, _mm_movehl_ps(s, s));
  return _mm_cvtss_f32(_mm_add_ss(s, _mm_shuffle_ps(s, s, 1)));
}
#elif defined(__x86_64__) && SPARSEMOCAP_KNN_WIDTH == 4
SPARSEMOCAP_KNN_INLINE bool any_lane(const VI& pass) { return _mm_movemask_ps(reinterpret_cast<__m128>(pass)) != 0; }
SPARSEMOCAP_KNN_INLINE float lane_sum(const VF& v) {
  __m128 s = _mm_add_ps(v, _mm_movehl_ps(v, v));
  return _mm_cvtss_f32(_mm_add_ss(s, _mm_shuffle_ps(s, s, 1)));
}
#else
SPARSEMOCAP_KNN_INLINE bool any_lane(const VI& pass) {
  std::uint64_t bits[kW / 2];
  std::memcpy(bits, &pass, sizeof bits);
  std::uint64_t any = 0;
  for (std::size_t i = 0; i < kW / 2; ++i) any |= bits[i];
  return any != 0;
}
SPARSEMOCAP_KNN_INLINE float lane_sum(const VF& v) {
  float acc = 0.0f;
  for (std::size_t i = 0; i < kW; ++i) acc += v[i];
  return acc;
}
#endif

/// Four or eight columns of the squared distance from a point to a box.
SPARSEMOCAP_KNN_INLINE void box_columns(const float* q, const float* lo, const float* hi, std::size_t c, VF& acc) {
  const VF zero = {};
  const VF qc = load(q + c), l = load(lo + c), h = load(hi + c);
  const VF below = l - qc;
  const VF above = qc - h;
  VF gap = below > above ? below : above;
  gap = gap > zero ? gap : zero;
  acc += gap * gap;
}

/// Whether the squared distance from a point to a box, both padded to whole
/// registers of 8 (padding: box -inf..+inf, so it adds 0), exceeds `limit`: a
/// lower bound for pruning only. Stops as soon as the partial sum exceeds the
/// limit (a sum of non-negative floats never decreases as terms are added).
SPARSEMOCAP_KNN_INLINE bool box_beyond(const float* q, const float* lo, const float* hi, std::size_t padded_dim, double limit) {
  VF acc = {};
  std::size_t c = 0;
  for (; c + 8 < padded_dim; c += 8) {  // a test every 8 columns
    for (std::size_t j = 0; j < 8; j += kW) box_columns(q, lo, hi, c + j, acc);
    if (static_cast<double>(lane_sum(acc)) > limit) return true;
  }
  for (; c < padded_dim; c += kW) box_columns(q, lo, hi, c, acc);
  return static_cast<double>(lane_sum(acc)) > limit;
}

/// One column of a block: a[r] += (x - q)^2 for each register r.
SPARSEMOCAP_KNN_INLINE void block_column(const float* block, const float* qv, std::size_t c, VF* a) {
  const VF qc = load(qv + c * kBroadcast);
  for (std::size_t r = 0; r < kRegs; ++r) {
    const VF t = load(block + c * kLanes + r * kW) - qc;
    const VF sq = t * t;
    a[r] += sq;
  }
}

SPARSEMOCAP_KNN_INLINE bool any_within(const VF* a, float limit) {
  const VF lim = splat(limit);
  VI pass = a[0] <= lim;
  for (std::size_t r = 1; r < kRegs; ++r) pass |= a[r] <= lim;
  return any_lane(pass);
}

/// Squared distances of a block's rows into d2[0..kLanes); returns whether any
/// is <= limit. With Exit, returns false as soon as no lane's partial sum is
/// <= limit (d2 is then not written): partial sums of non-negative floats only
/// grow, so no lane could pass later. The sums are the same floats either way.
/// `stages` grows by the stages of kStage columns run (the last may be
/// shorter): the kernel's share of the search's work units.
template <std::size_t D, bool Exit>
inline bool block_distances(const float* block, const float* qv, std::size_t dim, float limit, float* d2,
                            std::size_t& stages) {
  const std::size_t n = D ? D : dim;
  VF a[kRegs];
  for (std::size_t r = 0; r < kRegs; ++r) a[r] = VF{};
  std::size_t c = 0;
  if (Exit) {
    // Whole stages, each followed by the test (unrolled: the loop and the
    // test would otherwise cost as much as the arithmetic).
    for (; c + kStage < n; c += kStage) {
#pragma GCC unroll 16
      for (std::size_t j = 0; j < kStage; ++j) block_column(block, qv, c + j, a);
      ++stages;
      if (!any_within(a, limit)) return false;
    }
  }
  stages += (n - c + kStage - 1) / kStage;
#pragma GCC unroll 16
  for (; c < n; ++c) block_column(block, qv, c, a);
  std::memcpy(d2, a, sizeof a);
  return any_within(a, limit);
}
#else
inline bool box_beyond(const float* q, const float* lo, const float* hi, std::size_t padded_dim, double limit) {
  float acc = 0.0f;
  for (std::size_t c = 0; c < padded_dim; ++c) {
    const float gap = std::max(0.0f, std::max(lo[c] - q[c], q[c] - hi[c]));
    acc += gap * gap;
  }
  return static_cast<double>(acc) > limit;
}

template <std::size_t D, bool Exit>
inline bool block_distances(const float* block, const float* qv, std::size_t dim, float limit, float* d2,
                            std::size_t& stages) {
  const std::size_t n = D ? D : dim;
  stages += (n + kStage - 1) / kStage;  // no early exit here: every stage runs
  float acc[kLanes] = {};
  for (std::size_t c = 0; c < n; ++c) {
    for (std::size_t j = 0; j < kLanes; ++j) {
      const float t = block[c * kLanes + j] - qv[c * kBroadcast];
      const float sq = t * t;
      acc[j] += sq;
    }
  }
  bool any = false;
  for (std::size_t j = 0; j < kLanes; ++j) {
    d2[j] = acc[j];
    any |= acc[j] <= limit;
  }
  return any;
}
#endif

template <std::size_t D>
class Searcher {
 public:
  /// `cap`: a key known to be >= the true k-th key (a warm start), or the
  /// largest key (none).
  /// `budget`: work units (see SearchWork) after which the search stops
  /// once it holds k hits; 0 = none (exact).
  Searcher(const KdTree::Impl& tree, SearchScratch& s, Key cap, std::size_t budget)
      : t_(tree), s_(s), q_(tree.rotated ? s.rquery.data() : s.query.data()), qv_(s.qregs.data()),
        sqv_(tree.rotated ? s.rqregs.data() : s.qregs.data()), off_(s.offsets.data()), cap_(cap),
        budget_(budget == 0 ? std::numeric_limits<std::size_t>::max() : budget) {
    th_.slack = 1.0 + static_cast<double>(tree.dim + 8) * std::ldexp(1.0, -22);
    th_.rotated = tree.rotated;
    th_.error = s.rotation_error;
    th_.underflow = std::ldexp(static_cast<double>(tree.dim), -149);
    if (cap_ != kNoCap) th_.update(cap_);
  }

  void run() {
    const std::size_t dim = t_.dim;
    double start = 0.0;
    for (std::size_t c = 0; c < dim; ++c) {
      const double v = q_[c];
      double d = 0.0;
      if (v < t_.box_lo[c]) d = t_.box_lo[c] - v;
      if (v > t_.box_hi[c]) d = v - t_.box_hi[c];
      off_[c] = d * d;
      start += off_[c];
    }
    visit(0, start);
    s_.work.units = work();
    s_.work.complete = !stopped_;
    s_.work.nodes = nodes_;
    s_.work.stages = stages_;
    s_.work.offers = offers_;
    s_.work.leaves = leaves_;
    s_.work.kernel_runs = kernel_runs_;
  }

  static constexpr Key kNoCap = std::numeric_limits<Key>::max();

 private:
  /// Offer row `pos` (tree order) with squared distance d2 (already <= th_.row).
  /// The budget's units (SearchWork::units).
  std::size_t work() const { return nodes_ + stages_ + offers_; }

  void offer(float d2, std::size_t pos) {
    ++offers_;
    const Key key = make_key(std::sqrt(d2), t_.row_of[pos]);
    KeyReservoir& results = s_.results;
    if (key >= results.bound()) return;
    if (results.offer(key) && results.bound() < cap_) th_.update(results.bound());
  }

  void scan(const Node& leaf) {
    const std::size_t dim = t_.dim;
    // The leaf's bounding box is a much tighter bound than its cell on rows
    // that lie near a low-dimensional manifold.
    const float* lo = t_.leaf_box.data() + static_cast<std::size_t>(leaf.right) * 2 * t_.padded_dim;
    ++leaves_;
    if (box_beyond(q_, lo, lo + t_.padded_dim, t_.padded_dim, th_.cell)) return;
    float d2[kLanes];
    const std::size_t first_block = leaf.begin / kLanes;
    const std::size_t last_block = (leaf.end - 1) / kLanes;
    const float* rblocks = t_.rblocks.data();
    kernel_runs_ += last_block - first_block + 1;
    for (std::size_t b = first_block; b <= last_block; ++b) {
      // Rotated trees: a first test in the search space, where the leading
      // columns carry most of the distance, so the early exit comes soon.
      if (t_.rotated) {
        if (!block_distances<D, true>(rblocks + b * dim * kLanes, sqv_, dim, th_.srow, d2, stages_)) continue;
        ++kernel_runs_;  // the block's second run
      }
      if (!block_distances<D, true>(t_.blocks.data() + b * dim * kLanes, qv_, dim, th_.row, d2, stages_)) continue;
      const std::size_t base = b * kLanes;
      const std::size_t j0 = std::max<std::size_t>(leaf.begin, base) - base;
      const std::size_t j1 = std::min<std::size_t>(leaf.end, base + kLanes) - base;
      for (std::size_t j = j0; j < j1; ++j) {
        if (d2[j] <= th_.row) offer(d2[j], base + j);
      }
    }
  }

  void visit(std::uint32_t id, double mindist) {
    if (stopped_) return;
    ++nodes_;  // a node reached (a sparse neighbourhood reaches many, most pruned)
    const Node& node = t_.nodes[id];
    if (node.dim < 0) {
      scan(node);
      // The budget is checked per leaf, and never before k hits are held
      // (a seeded search's set fills only with rows below its cap).
      if (work() >= budget_ && s_.results.full()) stopped_ = true;
      return;
    }
    const auto c = static_cast<std::size_t>(node.dim);
    const double v = q_[c];
    const double to_lo = v - node.lo;  // > 0: the query is above the left child
    const double to_hi = v - node.hi;  // < 0: the query is below the right child
    std::uint32_t near_child, far_child;
    double cut;
    if (to_lo + to_hi < 0) {
      near_child = id + 1;
      far_child = node.right;
      cut = to_hi * to_hi;
    } else {
      near_child = node.right;
      far_child = id + 1;
      cut = to_lo * to_lo;
    }
    visit(near_child, mindist);
    const double saved = off_[c];
    const double far_dist = mindist + cut - saved;
    if (far_dist <= th_.cell) {
      off_[c] = cut;
      visit(far_child, far_dist);
      off_[c] = saved;
    }
  }

  const KdTree::Impl& t_;
  SearchScratch& s_;
  const float* q_;
  const float* qv_;   // the scaled query, broadcast (distances)
  const float* sqv_;  // the search-space query, broadcast (first test of a block)
  double* off_;
  Key cap_;
  std::size_t budget_;
  // What the search did (SearchWork); the budget counts nodes_ + stages_ + offers_.
  std::size_t nodes_ = 0, stages_ = 0, offers_ = 0, leaves_ = 0, kernel_runs_ = 0;
  bool stopped_ = false;
  Thresholds th_;
};

/// The k-th smallest key of the seed rows (tree positions in s.seed_keys'
/// place: see Impl::search), scored through the same block kernel as the
/// leaves, or kNoCap when there are fewer than k distinct seeds.
template <std::size_t D>
Key seed_cap(const KdTree::Impl& t, SearchScratch& s, const std::vector<RowIndex>& positions, std::size_t k,
             bool distinct) {
  const std::size_t dim = t.dim;
  s.seed_block.assign(dim * kLanes, 0.0f);
  s.seed_keys.clear();
  float d2[kLanes];
  for (std::size_t i = 0; i < positions.size(); i += kLanes) {
    const std::size_t m = std::min(kLanes, positions.size() - i);
    for (std::size_t j = 0; j < m; ++j) {
      for (std::size_t c = 0; c < dim; ++c) s.seed_block[c * kLanes + j] = t.value(positions[i + j], c);
    }
    std::size_t stages = 0;  // the seeds' scoring is not the search's work
    block_distances<D, false>(s.seed_block.data(), s.qregs.data(), dim, 0.0f, d2, stages);
    for (std::size_t j = 0; j < m; ++j) s.seed_keys.push_back(make_key(std::sqrt(d2[j]), t.row_of[positions[i + j]]));
  }
  std::vector<Key>& keys = s.seed_keys;
  if (!distinct) {  // a key names its row: equal keys are repeated seeds
    std::sort(keys.begin(), keys.end());
    keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  }
  if (keys.size() < k) return Searcher<D>::kNoCap;
  std::nth_element(keys.begin(), keys.begin() + static_cast<std::ptrdiff_t>(k - 1), keys.end());
  return keys[k - 1];
}

template <std::size_t D>
void search_dim(const KdTree::Impl& t, SearchScratch& s, const std::vector<RowIndex>& seeds, std::size_t k,
                bool distinct, std::size_t budget) {
  const Key cap = seeds.size() >= k ? seed_cap<D>(t, s, seeds, k, distinct) : Searcher<D>::kNoCap;
  Searcher<D>(t, s, cap, budget).run();
}


}  // namespace SPARSEMOCAP_KNN_NS
