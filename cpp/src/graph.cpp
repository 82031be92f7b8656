// Online lazy neighbourhood graph with acceleration-reconstruction edges
// (method, definitions and complexity in cpp/include/sparsemocap/graph.hpp).
#include "sparsemocap/graph.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <optional>
#include <string>
#include <utility>

#include "sparsemocap/errors.hpp"

namespace sparsemocap {
namespace {

enum EdgeKind : std::uint8_t { kNoEdge = 0, kTemporal = 1, kReconstructed = 2 };

/// One column of the window: the k hits of one frame and, per hit, the best
/// path ending there (structure of arrays, reused across pushes).
struct Column {
  std::size_t k = 0;
  std::vector<std::int64_t> index;    // database frame
  std::vector<float> dist;            // k-NN distance
  std::vector<std::int32_t> clip;     // clip of the frame
  std::vector<std::int32_t> len;      // nodes on the best path (<= w)
  std::vector<std::int32_t> n_rec;    // reconstruction edges on it
  std::vector<double> sum;            // summed cost of its nodes and edges
  std::vector<std::uint8_t> kind;     // EdgeKind of the incoming edge
  std::vector<float> rec_dist;        // reconstruction distance of the incoming edge
  std::vector<std::int32_t> anc;      // [k][w-1] slots of the path's nodes 1..w-1 columns back
  std::vector<std::int32_t> order;    // slots sorted by (index, slot)
  std::vector<std::int64_t> sorted_index;  // index[order[p]]
  std::vector<float> measured;        // the reading s^t (3 * sensors)
  std::vector<float> X;               // reconstruction source terms [3S][k], lazily
  bool x_ready = false;

  void resize(std::size_t n, std::size_t chain, std::size_t n_comp) {
    k = n;
    index.resize(n);
    dist.resize(n);
    clip.resize(n);
    len.resize(n);
    n_rec.resize(n);
    sum.resize(n);
    kind.resize(n);
    rec_dist.resize(n);
    anc.resize(n * chain);
    order.resize(n);
    sorted_index.resize(n);
    measured.resize(n_comp);
    X.reserve(n_comp * n);  // sized when first needed, never reallocated after warm-up
    x_ready = false;
  }

  std::size_t bytes() const noexcept {
    return index.capacity() * sizeof(std::int64_t) + dist.capacity() * sizeof(float) +
           clip.capacity() * sizeof(std::int32_t) + len.capacity() * sizeof(std::int32_t) +
           n_rec.capacity() * sizeof(std::int32_t) + sum.capacity() * sizeof(double) +
           kind.capacity() * sizeof(std::uint8_t) + rec_dist.capacity() * sizeof(float) +
           anc.capacity() * sizeof(std::int32_t) + order.capacity() * sizeof(std::int32_t) +
           sorted_index.capacity() * sizeof(std::int64_t) + measured.capacity() * sizeof(float) +
           X.capacity() * sizeof(float);
  }
};

/// A candidate extension of a predecessor's path by one node.
struct Extension {
  std::int32_t len = 0;
  std::int32_t n_rec = 0;
  double sum = 0.0;
};

GraphConfig resolve(GraphConfig c) {
  if (c.window < 2)
    throw InvalidArgument("NeighbourhoodGraph: window must be >= 2, got " +
                          std::to_string(c.window));
  if (c.window > (1u << 16))
    throw InvalidArgument("NeighbourhoodGraph: window must be <= 65536, got " +
                          std::to_string(c.window));
  if (c.min_path == 0) c.min_path = c.window;
  const std::size_t lo = std::min<std::size_t>(3, c.window);
  if (c.min_path < lo || c.min_path > c.window)
    throw InvalidArgument("NeighbourhoodGraph: min_path must be in [" + std::to_string(lo) +
                          ", window = " + std::to_string(c.window) + "], got " +
                          std::to_string(c.min_path));
  if (c.max_step < 1) throw InvalidArgument("NeighbourhoodGraph: max_step must be >= 1, got 0");
  if (c.n_paths < 1) throw InvalidArgument("NeighbourhoodGraph: n_paths must be >= 1, got 0");
  if (std::isnan(c.threshold) || c.threshold < 0.0f)
    throw InvalidArgument("NeighbourhoodGraph: threshold must be >= 0 (or +inf), got " +
                          std::to_string(c.threshold));
  if (!std::isfinite(c.reconstruction_cost_weight) || c.reconstruction_cost_weight < 0.0f)
    throw InvalidArgument("NeighbourhoodGraph: reconstruction_cost_weight must be finite and >= 0");
  if (c.trigger != ReconstructionTrigger::kNoPathReachesMin &&
      c.trigger != ReconstructionTrigger::kAlways)
    throw InvalidArgument("NeighbourhoodGraph: unknown reconstruction trigger");
  return c;
}

}  // namespace

struct NeighbourhoodGraph::Impl {
  KinematicsView kin;
  std::vector<std::size_t> sites;
  std::vector<float> weights;
  GraphConfig cfg;
  std::optional<AccelReconstructor> rec;
  std::size_t w = 0;       // window
  std::size_t chain = 0;   // w - 1
  std::size_t n_comp = 0;  // 3 * sensors
  double lambda = 0.0;

  std::vector<Column> ring;  // w + 1 columns
  std::size_t head = 0;      // ring position of the newest column
  std::uint64_t pushed = 0;  // pushes since reset

  // Scratch, reused.
  std::vector<std::int32_t> needy;         // slots of the new column without temporal edge
  std::vector<std::int64_t> needy_index;   // their frames
  std::vector<float> Y;                    // [3S][needy]
  std::vector<float> best_d2;
  std::vector<std::int32_t> best_src;
  std::vector<std::int32_t> rank;
  std::size_t scratch_k = 0;  // the scratch vectors hold at least this many nodes
  std::vector<std::uint64_t> keys;  // sort keys of a column
  static constexpr unsigned kSlotBits = 24;
  std::vector<std::int64_t> hit_index;  // push(const Hit*) split into arrays
  std::vector<float> hit_dist;

  FrameResult result;
  GraphStats stats;

  /// Column m pushes back from the newest (m = 0 is the newest).
  Column& col(std::size_t m) { return ring[(head + ring.size() - m) % ring.size()]; }

  Extension extend(const Column& prev, std::int32_t i, double node_cost, bool rec_edge) {
    const auto ui = static_cast<std::size_t>(i);
    const std::int32_t li = prev.len[ui];
    Extension e;
    const std::int32_t add_rec = rec_edge ? 1 : 0;
    if (static_cast<std::size_t>(li) < w) {
      e.len = li + 1;
      e.sum = prev.sum[ui] + node_cost;
      e.n_rec = prev.n_rec[ui] + add_rec;
      return e;
    }
    // A w-node path: its oldest node (column t-w, still in the ring) and the
    // edge into the next one (column t-w+1) drop out.
    const std::int32_t* a = prev.anc.data() + ui * chain;
    const Column& oldest_col = col(w);
    const auto oldest = static_cast<std::size_t>(a[w - 2]);
    const Column& second_col = w >= 3 ? col(w - 1) : prev;
    const auto second = static_cast<std::size_t>(w >= 3 ? a[w - 3] : i);
    e.len = static_cast<std::int32_t>(w);
    e.sum = prev.sum[ui] - static_cast<double>(oldest_col.dist[oldest]) -
            lambda * static_cast<double>(second_col.rec_dist[second]) + node_cost;
    e.n_rec = prev.n_rec[ui] - (second_col.kind[second] == kReconstructed ? 1 : 0) + add_rec;
    return e;
  }

  void link(Column& cur, std::size_t j, const Column& prev, std::int32_t i, const Extension& e,
            EdgeKind kind, float rec_distance) {
    cur.len[j] = e.len;
    cur.sum[j] = e.sum;
    cur.n_rec[j] = e.n_rec;
    cur.kind[j] = kind;
    cur.rec_dist[j] = rec_distance;
    std::int32_t* row = cur.anc.data() + j * chain;
    row[0] = i;
    if (chain > 1) {
      const std::int32_t* from = prev.anc.data() + static_cast<std::size_t>(i) * chain;
      std::copy(from, from + (chain - 1), row + 1);
    }
  }

  void validate_push(const std::int64_t* indices, const float* distances, std::size_t k,
                     const float* measured) const {
    if (k > static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max()))
      throw InvalidArgument("NeighbourhoodGraph::push: too many hits");
    if (k > 0 && (indices == nullptr || distances == nullptr))
      throw InvalidArgument("NeighbourhoodGraph::push: indices or distances is null");
    for (std::size_t s = 0; s < k; ++s) {
      if (indices[s] < 0 || static_cast<std::uint64_t>(indices[s]) >= kin.n_frames)
        throw InvalidArgument("NeighbourhoodGraph::push: hit " + std::to_string(s) +
                              " has index " + std::to_string(indices[s]) +
                              " out of range [0, " + std::to_string(kin.n_frames) + ")");
      if (!std::isfinite(distances[s]) || distances[s] < 0.0f)
        throw InvalidArgument("NeighbourhoodGraph::push: hit " + std::to_string(s) +
                              " has distance " + std::to_string(distances[s]) +
                              "; distances must be finite and >= 0");
    }
    if (cfg.accel_edges) {
      if (measured == nullptr)
        throw InvalidArgument("NeighbourhoodGraph::push: the reading is needed (" +
                              std::to_string(n_comp) + " floats) when reconstruction is on");
      for (std::size_t c = 0; c < n_comp; ++c)
        if (!std::isfinite(measured[c]))
          throw InvalidArgument("NeighbourhoodGraph::push: reading value " + std::to_string(c) +
                                " is not finite");
    }
  }

  /// Sorts the column's slots by (database index, slot) into order and
  /// sorted_index. Packed 64-bit keys (index << 24 | slot) when they fit,
  /// else an indirect comparison sort.
  void sort_column(Column& c) {
    const std::int64_t* idx = c.index.data();
    const auto n = static_cast<std::ptrdiff_t>(c.k);
    if (c.k < (std::size_t{1} << kSlotBits) && kin.n_frames < (std::size_t{1} << (63 - kSlotBits))) {
      keys.resize(c.k);
      for (std::size_t p = 0; p < c.k; ++p)
        keys[p] = (static_cast<std::uint64_t>(idx[p]) << kSlotBits) | p;
      std::sort(keys.begin(), keys.begin() + n);
      constexpr std::uint64_t mask = (std::uint64_t{1} << kSlotBits) - 1;
      for (std::size_t p = 0; p < c.k; ++p) {
        c.order[p] = static_cast<std::int32_t>(keys[p] & mask);
        c.sorted_index[p] = static_cast<std::int64_t>(keys[p] >> kSlotBits);
      }
      return;
    }
    std::iota(c.order.begin(), c.order.begin() + n, 0);
    std::sort(c.order.begin(), c.order.begin() + n, [idx](std::int32_t a, std::int32_t b) {
      return idx[a] != idx[b] ? idx[a] < idx[b] : a < b;
    });
    for (std::size_t p = 0; p < c.k; ++p)
      c.sorted_index[p] = idx[static_cast<std::size_t>(c.order[p])];
  }

  const FrameResult& push(const std::int64_t* indices, const float* distances, std::size_t k,
                          const float* measured) {
    validate_push(indices, distances, k, measured);
    if (pushed > 0) head = (head + 1) % ring.size();
    if (k > scratch_k) {
      needy.reserve(k);
      needy_index.reserve(k);
      Y.reserve(n_comp * k);
      best_d2.reserve(k);
      best_src.reserve(k);
      rank.reserve(k);
      keys.reserve(k);
      scratch_k = k;
    }
    Column& cur = ring[head];
    cur.resize(k, chain, cfg.accel_edges ? n_comp : 0);
    if (cfg.accel_edges) std::copy(measured, measured + n_comp, cur.measured.begin());
    for (std::size_t j = 0; j < k; ++j) {
      cur.index[j] = indices[j];
      cur.dist[j] = distances[j];
      cur.clip[j] = kin.clip_index[indices[j]];
      cur.len[j] = 1;
      cur.sum[j] = distances[j];
      cur.n_rec[j] = 0;
      cur.kind[j] = kNoEdge;
      cur.rec_dist[j] = 0.0f;
    }
    std::fill(cur.anc.begin(), cur.anc.begin() + static_cast<std::ptrdiff_t>(k * chain), -1);

    FrameResult& res = result;
    res.paths.clear();
    res.nodes.clear();
    res.reconstruction_triggered = false;
    res.reconstructed_edges = 0;
    res.temporal_nodes = 0;

    Column* prev = pushed > 0 ? &col(1) : nullptr;
    if (prev != nullptr && prev->k == 0) prev = nullptr;

    // Temporal edges. Both columns sorted by database index, a merge sweep
    // finds for each j the previous nodes in [j - max_step, j - 1]: O(k +
    // edges) after the O(k log k) sort of the new column (which the next
    // push reuses). Same clip only.
    sort_column(cur);
    if (prev != nullptr) {
      const auto step = static_cast<std::int64_t>(cfg.max_step);
      const std::int64_t* ps = prev->sorted_index.data();
      const std::size_t pk = prev->k;
      std::size_t lo = 0;
      for (std::size_t q = 0; q < k; ++q) {
        const auto j = static_cast<std::size_t>(cur.order[q]);
        const std::int64_t fj = cur.sorted_index[q];
        while (lo < pk && ps[lo] < fj - step) ++lo;
        Extension best;
        std::int32_t best_i = -1;
        for (std::size_t p = lo; p < pk && ps[p] < fj; ++p) {
          const std::int32_t i = prev->order[p];
          if (prev->clip[static_cast<std::size_t>(i)] != cur.clip[j]) continue;
          const Extension e = extend(*prev, i, static_cast<double>(cur.dist[j]), false);
          if (best_i < 0 || e.len > best.len || (e.len == best.len && e.sum < best.sum)) {
            best = e;
            best_i = i;
          }
        }
        if (best_i >= 0) {
          link(cur, j, *prev, best_i, best, kTemporal, 0.0f);
          ++res.temporal_nodes;
        }
      }
    }

    const auto min_len = static_cast<std::int32_t>(cfg.min_path);
    bool any_reach = false;
    for (std::size_t j = 0; j < k && !any_reach; ++j) any_reach = cur.len[j] >= min_len;

    // Reconstruction edges for the nodes without a temporal edge.
    if (rec && prev != nullptr &&
        (cfg.trigger == ReconstructionTrigger::kAlways || !any_reach)) {
      needy.clear();
      needy_index.clear();
      for (std::size_t j = 0; j < k; ++j)
        if (cur.kind[j] == kNoEdge) {
          needy.push_back(static_cast<std::int32_t>(j));
          needy_index.push_back(cur.index[j]);
        }
      const std::size_t m = needy.size();
      if (m > 0) {
        res.reconstruction_triggered = true;
        if (!prev->x_ready) {
          prev->X.resize(n_comp * prev->k);
          rec->prepare_sources(prev->index.data(), prev->k, prev->measured.data(),
                               prev->X.data(), prev->k);
          prev->x_ready = true;
        }
        Y.resize(n_comp * m);
        best_d2.resize(m);
        best_src.resize(m);
        rec->prepare_targets(needy_index.data(), m, cur.measured.data(), Y.data(), m);
        AccelReconstructor::nearest_sources(prev->X.data(), prev->k, prev->k, Y.data(), m, m,
                                            n_comp, best_d2.data(), best_src.data());
        for (std::size_t q = 0; q < m; ++q) {
          const std::int32_t i = best_src[q];
          if (i < 0) continue;
          const float d = std::sqrt(best_d2[q]);
          if (!(d < cfg.threshold)) continue;
          const auto j = static_cast<std::size_t>(needy[q]);
          const double node_cost = static_cast<double>(cur.dist[j]) + lambda * d;
          const Extension e = extend(*prev, i, node_cost, true);
          link(cur, j, *prev, i, e, kReconstructed, d);
          ++res.reconstructed_edges;
        }
        if (!any_reach)
          for (std::size_t q = 0; q < m && !any_reach; ++q)
            any_reach = cur.len[static_cast<std::size_t>(needy[q])] >= min_len;
      }
    }
    res.any_reaches_min_path = any_reach;

    // The best paths ending in the new column.
    rank.clear();
    for (std::size_t j = 0; j < k; ++j)
      if (!any_reach || cur.len[j] >= min_len) rank.push_back(static_cast<std::int32_t>(j));
    const std::size_t n_out = std::min(cfg.n_paths, rank.size());
    const Column& c = cur;
    auto cost = [&c](std::int32_t s) {
      const auto u = static_cast<std::size_t>(s);
      return c.sum[u] / static_cast<double>(c.len[u]);
    };
    if (any_reach) {
      std::partial_sort(rank.begin(), rank.begin() + static_cast<std::ptrdiff_t>(n_out),
                        rank.end(), [&](std::int32_t a, std::int32_t b) {
                          const double ca = cost(a), cb = cost(b);
                          return ca != cb ? ca < cb : a < b;
                        });
    } else {
      std::partial_sort(rank.begin(), rank.begin() + static_cast<std::ptrdiff_t>(n_out),
                        rank.end(), [&](std::int32_t a, std::int32_t b) {
                          const auto ua = static_cast<std::size_t>(a);
                          const auto ub = static_cast<std::size_t>(b);
                          if (c.len[ua] != c.len[ub]) return c.len[ua] > c.len[ub];
                          const double ca = cost(a), cb = cost(b);
                          return ca != cb ? ca < cb : a < b;
                        });
    }
    for (std::size_t r = 0; r < n_out; ++r) {
      const auto j = static_cast<std::size_t>(rank[r]);
      GraphPath path;
      path.offset = res.nodes.size();
      path.length = static_cast<std::size_t>(cur.len[j]);
      path.cost = cost(rank[r]);
      path.n_reconstructed = static_cast<std::size_t>(cur.n_rec[j]);
      path.n_temporal = path.length - 1 - path.n_reconstructed;
      path.reaches_min_path = cur.len[j] >= min_len;
      path.slot = j;
      const std::int32_t* row = cur.anc.data() + j * chain;
      for (std::size_t back = path.length - 1; back >= 1; --back)
        res.nodes.push_back(col(back).index[static_cast<std::size_t>(row[back - 1])]);
      res.nodes.push_back(cur.index[j]);
      res.paths.push_back(path);
    }

    ++pushed;

    ++stats.frames;
    if (res.reconstruction_triggered) ++stats.reconstructed_frames;
    if (res.reconstructed_edges > 0) ++stats.frames_with_reconstructed_edges;
    stats.reconstructed_edges += res.reconstructed_edges;
    if (!res.paths.empty()) {
      const GraphPath& best = res.paths.front();
      if (best.n_reconstructed > 0) ++stats.reconstructed_paths;
      stats.reconstructed_path_edges += best.n_reconstructed;
      if (best.reaches_min_path) ++stats.frames_reaching_min_path;
    }
    return res;
  }

  void reset() noexcept {
    for (Column& c : ring) {
      c.k = 0;
      c.x_ready = false;
    }
    head = 0;
    pushed = 0;
    result.paths.clear();
    result.nodes.clear();
    result.any_reaches_min_path = false;
    result.reconstruction_triggered = false;
    result.reconstructed_edges = 0;
    result.temporal_nodes = 0;
    stats = GraphStats{};
  }

  std::size_t bytes() const noexcept {
    std::size_t b = sizeof(Impl) + ring.capacity() * sizeof(Column);
    for (const Column& c : ring) b += c.bytes();
    b += needy.capacity() * sizeof(std::int32_t) + needy_index.capacity() * sizeof(std::int64_t) +
         Y.capacity() * sizeof(float) + best_d2.capacity() * sizeof(float) +
         best_src.capacity() * sizeof(std::int32_t) + rank.capacity() * sizeof(std::int32_t) +
         hit_index.capacity() * sizeof(std::int64_t) + hit_dist.capacity() * sizeof(float) +
         keys.capacity() * sizeof(std::uint64_t) +
         result.paths.capacity() * sizeof(GraphPath) +
         result.nodes.capacity() * sizeof(std::int64_t);
    return b;
  }
};

NeighbourhoodGraph::NeighbourhoodGraph(const KinematicsView& kinematics,
                                       std::vector<std::size_t> sites,
                                       std::vector<float> weights, const GraphConfig& config)
    : impl_(std::make_unique<Impl>()) {
  Impl& im = *impl_;
  im.cfg = resolve(config);
  kinematics.validate(im.cfg.accel_edges);
  im.kin = kinematics;
  if (im.cfg.accel_edges) {
    im.rec.emplace(kinematics, sites, weights, im.cfg.stencil);
    im.weights = im.rec->weights();
  } else {
    if (!weights.empty() && weights.size() != sites.size())
      throw InvalidArgument("NeighbourhoodGraph: " + std::to_string(weights.size()) +
                            " weights given for " + std::to_string(sites.size()) + " sensors");
    im.weights = weights.empty() ? std::vector<float>(sites.size(), 1.0f) : std::move(weights);
  }
  im.sites = std::move(sites);
  im.w = im.cfg.window;
  im.chain = im.w - 1;
  im.n_comp = 3 * im.sites.size();
  im.lambda = static_cast<double>(im.cfg.reconstruction_cost_weight);
  im.ring.resize(im.w + 1);
  im.result.paths.reserve(im.cfg.n_paths);
  im.result.nodes.reserve(im.cfg.n_paths * im.w);
}

NeighbourhoodGraph::~NeighbourhoodGraph() = default;
NeighbourhoodGraph::NeighbourhoodGraph(NeighbourhoodGraph&&) noexcept = default;
NeighbourhoodGraph& NeighbourhoodGraph::operator=(NeighbourhoodGraph&&) noexcept = default;

const FrameResult& NeighbourhoodGraph::push(const std::int64_t* indices, const float* distances,
                                            std::size_t k, const float* measured) {
  return impl_->push(indices, distances, k, measured);
}

const FrameResult& NeighbourhoodGraph::push(const Hit* hits, std::size_t k,
                                            const float* measured) {
  if (k > 0 && hits == nullptr) throw InvalidArgument("NeighbourhoodGraph::push: hits is null");
  // Hits are array-of-structures; the graph reads structure-of-arrays.
  Impl& im = *impl_;
  im.hit_index.resize(k);
  im.hit_dist.resize(k);
  for (std::size_t s = 0; s < k; ++s) {
    im.hit_index[s] = hits[s].index;
    im.hit_dist[s] = hits[s].distance;
  }
  return im.push(im.hit_index.data(), im.hit_dist.data(), k, measured);
}

void NeighbourhoodGraph::reset() noexcept { impl_->reset(); }
const FrameResult& NeighbourhoodGraph::last() const noexcept { return impl_->result; }
const GraphStats& NeighbourhoodGraph::stats() const noexcept { return impl_->stats; }
const GraphConfig& NeighbourhoodGraph::config() const noexcept { return impl_->cfg; }
std::size_t NeighbourhoodGraph::n_sensors() const noexcept { return impl_->sites.size(); }
const std::vector<std::size_t>& NeighbourhoodGraph::sites() const noexcept {
  return impl_->sites;
}
const std::vector<float>& NeighbourhoodGraph::weights() const noexcept { return impl_->weights; }
std::size_t NeighbourhoodGraph::size() const noexcept {
  return static_cast<std::size_t>(
      std::min<std::uint64_t>(impl_->pushed, static_cast<std::uint64_t>(impl_->w)));
}
const AccelReconstructor* NeighbourhoodGraph::reconstructor() const noexcept {
  return impl_->rec ? &*impl_->rec : nullptr;
}
std::size_t NeighbourhoodGraph::state_bytes() const noexcept { return impl_->bytes(); }

}  // namespace sparsemocap
