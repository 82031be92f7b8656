// Online lazy neighbourhood graph: hand-built databases with known answers
// (replay, jump between clips, tempo), validation, the ring buffer against a
// naive re-computation, and memory reuse.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <deque>
#include <limits>
#include <numeric>
#include <optional>
#include <random>
#include <vector>

#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__)
#include <malloc.h>
#define SMC_HAVE_MALLINFO2 (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 33))
#else
#define SMC_HAVE_MALLINFO2 0
#endif

#include "sparsemocap/errors.hpp"
#include "sparsemocap/graph.hpp"

namespace {

using sparsemocap::AccelReconstructor;
using sparsemocap::AccelStencil;
using sparsemocap::FrameResult;
using sparsemocap::GraphConfig;
using sparsemocap::GraphPath;
using sparsemocap::Hit;
using sparsemocap::InvalidArgument;
using sparsemocap::KinematicsView;
using sparsemocap::NeighbourhoodGraph;
using sparsemocap::ReconstructionTrigger;

constexpr double kPi = 3.14159265358979323846;

/// Sensor kinematics built frame by frame.
struct Kin {
  std::size_t sites = 1;
  float fps = 30.0f;
  std::vector<std::int32_t> clip;
  std::vector<float> pos, ori, vel, height, yaw_rate;

  void add(std::int32_t c, const std::vector<float>& p, std::vector<float> q = {},
           std::vector<float> v = {0, 0, 0}, float h = 1.0f, float w = 0.0f) {
    if (q.empty())
      for (std::size_t s = 0; s < sites; ++s) q.insert(q.end(), {0.f, 0.f, 0.f, 1.f});
    clip.push_back(c);
    pos.insert(pos.end(), p.begin(), p.end());
    ori.insert(ori.end(), q.begin(), q.end());
    vel.insert(vel.end(), v.begin(), v.end());
    height.push_back(h);
    yaw_rate.push_back(w);
  }

  KinematicsView view() const {
    KinematicsView k;
    k.n_frames = clip.size();
    k.n_sites = sites;
    k.clip_index = clip.data();
    k.site_positions = pos.data();
    k.site_orientations = ori.data();
    k.root_velocity = vel.data();
    k.root_height = height.data();
    k.root_yaw_rate = yaw_rate.data();
    k.fps = fps;
    return k;
  }
};

// The swinging-wrist database: one site on a static root.
//   frames  0..29  clip 0 ("A"): x = A sin(W t), t = frame / fps
//   frames 30..59  clip 1 ("B"): the same motion continued (t = 1 s .. 2 s),
//                  stored as another clip, so no temporal edge joins 29 -> 30
//   frames 60..99  clip 2 ("C"): a different, faster motion (distractors)
// The reading at query time t is the analytic specific force of the motion.
constexpr double kAmp = 0.3;
constexpr double kOmega = 2 * kPi * 0.7;
constexpr int kC0 = 60, kCn = 40;

float motion_x(double t) { return static_cast<float>(kAmp * std::sin(kOmega * t)); }

Kin swing_db() {
  Kin k;
  for (int n = 0; n < 60; ++n) k.add(n < 30 ? 0 : 1, {motion_x(n / 30.0), 0.5f, 0.1f});
  for (int n = 0; n < kCn; ++n) {
    const double t = n / 30.0;
    k.add(2, {static_cast<float>(0.5 * std::cos(3 * kOmega * t)), 0.2f,
              static_cast<float>(0.3 * std::sin(2 * kOmega * t))});
  }
  return k;
}

std::vector<float> swing_reading(int t) {
  const double s = t / 30.0;
  return {static_cast<float>(-kAmp * kOmega * kOmega * std::sin(kOmega * s)), 9.81f, 0.0f};
}

/// A column: the true frame at distance 0.1, then `n_distract` frames of the
/// distractor clip that never form temporal edges (steps of 7).
struct Column {
  std::vector<std::int64_t> idx;
  std::vector<float> dist;
};

Column swing_column(std::int64_t truth, int t, int n_distract = 3) {
  Column c;
  c.idx.push_back(truth);
  c.dist.push_back(0.1f);
  for (int d = 0; d < n_distract; ++d) {
    c.idx.push_back(kC0 + (7 * t + 13 * d) % kCn);
    c.dist.push_back(1.0f + 0.01f * static_cast<float>(d));
  }
  return c;
}

GraphConfig config(std::size_t w, bool reconstruct) {
  GraphConfig c;
  c.window = w;
  c.accel_edges = reconstruct;
  c.threshold = 1.0f;
  return c;
}

const FrameResult& push(NeighbourhoodGraph& g, const Column& c, const std::vector<float>& m) {
  return g.push(c.idx.data(), c.dist.data(), c.idx.size(), m.data());
}

std::vector<std::int64_t> nodes_of(const FrameResult& r, std::size_t p) {
  return {r.path_nodes(p), r.path_nodes(p) + r.paths[p].length};
}

std::vector<std::int64_t> range(std::int64_t first, std::int64_t last) {
  std::vector<std::int64_t> v;
  for (std::int64_t i = first; i <= last; ++i) v.push_back(i);
  return v;
}

// Replaying clip A exactly: temporal edges only, the best path is the clip's
// own frame sequence, its cost the mean distance.
TEST(NeighbourhoodGraph, ReplayFollowsTemporalEdges) {
  const Kin db = swing_db();
  for (bool reconstruct : {true, false}) {
    const std::size_t w = 8;
    NeighbourhoodGraph g(db.view(), {0}, {}, config(w, reconstruct));
    EXPECT_EQ(g.config().min_path, w);
    for (int t = 0; t < 30; ++t) {
      const FrameResult& r = push(g, swing_column(t, t), swing_reading(t));
      ASSERT_FALSE(r.paths.empty());
      const GraphPath& best = r.paths[0];
      const auto len = std::min<std::size_t>(static_cast<std::size_t>(t) + 1, w);
      EXPECT_EQ(best.length, len) << t;
      EXPECT_EQ(nodes_of(r, 0), range(t - static_cast<std::int64_t>(len) + 1, t));
      EXPECT_EQ(best.n_temporal, len - 1);
      EXPECT_EQ(best.n_reconstructed, 0u);
      EXPECT_NEAR(best.cost, 0.1, 1e-6);
      EXPECT_EQ(best.reaches_min_path, len >= w);
      EXPECT_EQ(r.any_reaches_min_path, len >= w);
      EXPECT_EQ(r.temporal_nodes, t == 0 ? 0u : 1u);
      if (len >= w) {
        EXPECT_EQ(r.paths.size(), 1u);  // only the true path reaches M
        EXPECT_FALSE(r.reconstruction_triggered);
      }
    }
    const auto& s = g.stats();
    EXPECT_EQ(s.frames, 30u);
    EXPECT_EQ(s.reconstructed_paths, 0u);
    EXPECT_EQ(s.frames_reaching_min_path, 30u - (w - 1));
    // Reconstruction is needed only while the window fills (frames 1..w-2),
    // for the distractors.
    EXPECT_EQ(s.reconstructed_frames, reconstruct ? w - 2 : 0u);
    EXPECT_DOUBLE_EQ(s.ratio(), reconstruct ? (w - 2) / 30.0 : 0.0);
  }
}

// A query that crosses from clip A into its continuation B: no temporal edge
// at the jump; the acceleration-reconstruction edge 29 -> 30 keeps the path.
TEST(NeighbourhoodGraph, JumpBetweenClipsUsesReconstructionEdge) {
  const Kin db = swing_db();
  const std::size_t w = 8;
  NeighbourhoodGraph g(db.view(), {0}, {}, config(w, true));
  for (int t = 0; t < 60; ++t) {
    const FrameResult& r = push(g, swing_column(t, t), swing_reading(t));
    const GraphPath& best = r.paths.at(0);
    EXPECT_EQ(nodes_of(r, 0), range(std::max(0, t - 7), t)) << t;
    EXPECT_NEAR(best.cost, 0.1, 1e-6);
    if (t == 30) {
      EXPECT_TRUE(r.reconstruction_triggered);
      EXPECT_GE(r.reconstructed_edges, 1u);
      EXPECT_EQ(best.n_reconstructed, 1u);
      EXPECT_EQ(best.n_temporal, w - 2);
      EXPECT_TRUE(best.reaches_min_path);
    }
    if (t > 30 && t <= 36) {  // the edge 29 -> 30 is still in the window
      EXPECT_FALSE(r.reconstruction_triggered);
      EXPECT_EQ(best.n_reconstructed, 1u) << t;
    }
    if (t > 36) {
      EXPECT_EQ(best.n_reconstructed, 0u) << t;
    }
  }
  const auto& s = g.stats();
  EXPECT_EQ(s.frames, 60u);
  EXPECT_EQ(s.reconstructed_frames, (w - 2) + 1);
  EXPECT_EQ(s.reconstructed_paths, w - 1);       // frames 30..36
  EXPECT_EQ(s.reconstructed_path_edges, w - 1);  // one edge on each
  EXPECT_GE(s.frames_with_reconstructed_edges, 1u);
  EXPECT_GE(s.reconstructed_edges, 1u);
  EXPECT_EQ(s.frames_reaching_min_path, 60u - (w - 1));

  // The accepted edge is cheap, the distractors' transitions are not.
  const AccelReconstructor* rec = g.reconstructor();
  ASSERT_NE(rec, nullptr);
  const auto m29 = swing_reading(29);
  EXPECT_LT(rec->distance(29, 30, m29.data()), 0.05f);
  for (int d = 0; d < 3; ++d)
    EXPECT_GT(rec->distance(kC0 + (7 * 29 + 13 * d) % kCn, 30, m29.data()), 1.0f);
}

// The Tautges baseline (reconstruction off) breaks the path at the jump: its
// length restarts at 1 and the longest (short) paths are reported, flagged.
TEST(NeighbourhoodGraph, WithoutReconstructionThePathBreaksAtTheJump) {
  const Kin db = swing_db();
  const std::size_t w = 8;
  NeighbourhoodGraph g(db.view(), {0}, {}, config(w, false));
  for (int t = 0; t < 60; ++t) {
    const FrameResult& r = push(g, swing_column(t, t), swing_reading(t));
    const GraphPath& best = r.paths.at(0);
    if (t >= 30 && t < 37) {
      const auto len = static_cast<std::size_t>(t - 30 + 1);
      EXPECT_EQ(best.length, len) << t;
      EXPECT_EQ(nodes_of(r, 0), range(30, t));
      EXPECT_FALSE(best.reaches_min_path);
      EXPECT_FALSE(r.any_reaches_min_path);
      EXPECT_EQ(r.paths.size(), 4u);  // every node, longest first
      for (std::size_t p = 1; p < r.paths.size(); ++p)
        EXPECT_LE(r.paths[p].length, r.paths[p - 1].length);
    }
    EXPECT_EQ(best.n_reconstructed, 0u);
    EXPECT_FALSE(r.reconstruction_triggered);
  }
  EXPECT_EQ(g.stats().reconstructed_edges, 0u);
  EXPECT_EQ(g.stats().frames_reaching_min_path, 60u - 2 * (w - 1));
}

// A threshold below the edge's distance rejects it: triggered, not accepted.
TEST(NeighbourhoodGraph, ThresholdRejectsReconstructionEdges) {
  const Kin db = swing_db();
  GraphConfig c = config(8, true);
  c.threshold = 1e-4f;
  NeighbourhoodGraph g(db.view(), {0}, {}, c);
  for (int t = 0; t < 31; ++t) push(g, swing_column(t, t), swing_reading(t));
  const FrameResult& r = g.last();
  EXPECT_TRUE(r.reconstruction_triggered);
  EXPECT_EQ(r.reconstructed_edges, 0u);
  EXPECT_EQ(r.paths.at(0).length, 1u);
  EXPECT_EQ(g.stats().reconstructed_edges, 0u);
  EXPECT_EQ(g.stats().frames_with_reconstructed_edges, 0u);
}

// lambda > 0 adds the reconstruction distance of the path's edges to the
// cost sum; it leaves the cost when the edge leaves the window.
TEST(NeighbourhoodGraph, ReconstructionCostWeight) {
  const Kin db = swing_db();
  GraphConfig c = config(8, true);
  c.reconstruction_cost_weight = 2.0f;
  NeighbourhoodGraph g(db.view(), {0}, {}, c);
  const auto m29 = swing_reading(29);
  const double d = g.reconstructor()->distance(29, 30, m29.data());
  for (int t = 0; t < 40; ++t) {
    const FrameResult& r = push(g, swing_column(t, t), swing_reading(t));
    if (t >= 30 && t <= 36) {
      EXPECT_NEAR(r.paths[0].cost, (0.8 + 2.0 * d) / 8, 1e-4) << t;
    }
    if (t == 37) {
      EXPECT_NEAR(r.paths[0].cost, 0.1, 1e-6);
    }
  }
}

// Tempo variation: a query playing clip A twice as fast (steps of 2) follows
// temporal edges when max_step >= 2, and not when max_step = 1.
TEST(NeighbourhoodGraph, TempoVariationWithinMaxStep) {
  const Kin db = swing_db();
  for (std::size_t max_step : {1u, 2u, 3u}) {
    GraphConfig c = config(6, false);
    c.max_step = max_step;
    NeighbourhoodGraph g(db.view(), {0}, {}, c);
    for (int t = 0; t < 15; ++t) {
      const FrameResult& r = push(g, swing_column(2 * t, t), {});
      const GraphPath& best = r.paths.at(0);
      if (max_step >= 2) {
        const auto len = std::min<std::size_t>(static_cast<std::size_t>(t) + 1, 6);
        EXPECT_EQ(best.length, len);
        std::vector<std::int64_t> expect;
        for (auto f = static_cast<std::int64_t>(t + 1 - len); f <= t; ++f) expect.push_back(2 * f);
        EXPECT_EQ(nodes_of(r, 0), expect);
        EXPECT_EQ(best.n_temporal, len - 1);
      } else {
        EXPECT_EQ(best.length, 1u);
      }
    }
  }
  // Mixed steps 1, 2, 3 with max_step = 3.
  GraphConfig c = config(8, false);
  c.max_step = 3;
  NeighbourhoodGraph g(db.view(), {0}, {}, c);
  std::vector<std::int64_t> frames;
  std::int64_t f = 0;
  for (int t = 0; t < 10; ++t) {
    frames.push_back(f);
    push(g, swing_column(f, t), {});
    f += 1 + t % 3;
  }
  EXPECT_EQ(g.last().paths.at(0).length, 8u);
  EXPECT_EQ(nodes_of(g.last(), 0), std::vector<std::int64_t>(frames.end() - 8, frames.end()));
}

// min_path < window: paths of M nodes qualify; the ranking is by cost.
TEST(NeighbourhoodGraph, MinPathBelowWindowAndRanking) {
  Kin db;
  for (int n = 0; n < 40; ++n) db.add(n < 20 ? 0 : 1, {0, 0, 0});
  GraphConfig c = config(6, false);
  c.min_path = 3;
  c.n_paths = 2;
  NeighbourhoodGraph g(db.view(), {}, {}, c);
  // Two temporal chains: frames 0,1,2,.. at distance 0.5 and 20,21,.. at 0.2,
  // the second one starting two frames later; plus an isolated hit.
  for (int t = 0; t < 6; ++t) {
    std::vector<std::int64_t> idx = {t, 39 - 5 * t};
    std::vector<float> dist = {0.5f, 0.05f};
    if (t >= 2) {
      idx.push_back(20 + t);
      dist.push_back(0.2f);
    }
    const FrameResult& r = g.push(idx.data(), dist.data(), idx.size(), nullptr);
    if (t < 2) {
      EXPECT_FALSE(r.any_reaches_min_path);
      EXPECT_EQ(r.paths[0].length, static_cast<std::size_t>(t + 1));
    } else if (t < 4) {
      // Only the first chain has >= 3 nodes.
      ASSERT_EQ(r.paths.size(), 1u);
      EXPECT_EQ(r.paths[0].slot, 0u);
    } else {
      ASSERT_EQ(r.paths.size(), 2u);
      EXPECT_EQ(r.paths[0].slot, 2u);  // cheaper
      EXPECT_NEAR(r.paths[0].cost, 0.2, 1e-6);
      EXPECT_EQ(r.paths[1].slot, 0u);
      EXPECT_NEAR(r.paths[1].cost, 0.5, 1e-6);
    }
  }
}

TEST(NeighbourhoodGraph, Validation) {
  const Kin db = swing_db();
  const KinematicsView v = db.view();
  auto make = [&](GraphConfig c) { NeighbourhoodGraph g(v, {0}, {}, c); };
  GraphConfig c;
  EXPECT_NO_THROW(make(c));
  c.window = 1;
  EXPECT_THROW(make(c), InvalidArgument);
  c = GraphConfig{};
  c.window = 2;  // the only M for w = 2 is 2
  EXPECT_NO_THROW(make(c));
  c.min_path = 3;
  EXPECT_THROW(make(c), InvalidArgument);
  c = GraphConfig{};
  c.min_path = 2;
  EXPECT_THROW(make(c), InvalidArgument);
  c.min_path = 9;
  EXPECT_THROW(make(c), InvalidArgument);
  c.min_path = 3;
  EXPECT_NO_THROW(make(c));
  c = GraphConfig{};
  c.max_step = 0;
  EXPECT_THROW(make(c), InvalidArgument);
  c = GraphConfig{};
  c.n_paths = 0;
  EXPECT_THROW(make(c), InvalidArgument);
  c = GraphConfig{};
  c.threshold = std::nanf("");
  EXPECT_THROW(make(c), InvalidArgument);
  c.threshold = -1.0f;
  EXPECT_THROW(make(c), InvalidArgument);
  c = GraphConfig{};
  c.reconstruction_cost_weight = -1.0f;
  EXPECT_THROW(make(c), InvalidArgument);
  c = GraphConfig{};
  EXPECT_THROW(NeighbourhoodGraph(v, {1}, {}, c), InvalidArgument);  // site out of range
  EXPECT_THROW(NeighbourhoodGraph(v, {0}, {1, 2}, c), InvalidArgument);
  KinematicsView no_clip = v;
  no_clip.clip_index = nullptr;
  EXPECT_THROW(NeighbourhoodGraph(no_clip, {0}, {}, c), InvalidArgument);
  KinematicsView clips_only = v;
  clips_only.site_positions = nullptr;
  EXPECT_THROW(NeighbourhoodGraph(clips_only, {0}, {}, c), InvalidArgument);
  c.accel_edges = false;
  EXPECT_NO_THROW(NeighbourhoodGraph(clips_only, {0}, {}, c));

  // push: nothing changes when it throws.
  NeighbourhoodGraph g(v, {0}, {}, GraphConfig{});
  const std::vector<float> m = {0, 9.81f, 0};
  std::vector<std::int64_t> idx = {1, 2};
  std::vector<float> dist = {0.1f, 0.2f};
  g.push(idx.data(), dist.data(), 2, m.data());
  idx[1] = 100;
  EXPECT_THROW(g.push(idx.data(), dist.data(), 2, m.data()), InvalidArgument);
  idx[1] = -1;
  EXPECT_THROW(g.push(idx.data(), dist.data(), 2, m.data()), InvalidArgument);
  idx[1] = 2;
  dist[1] = std::nanf("");
  EXPECT_THROW(g.push(idx.data(), dist.data(), 2, m.data()), InvalidArgument);
  dist[1] = -0.5f;
  EXPECT_THROW(g.push(idx.data(), dist.data(), 2, m.data()), InvalidArgument);
  dist[1] = 0.2f;
  EXPECT_THROW(g.push(idx.data(), dist.data(), 2, nullptr), InvalidArgument);
  const std::vector<float> bad = {0, std::numeric_limits<float>::infinity(), 0};
  EXPECT_THROW(g.push(idx.data(), dist.data(), 2, bad.data()), InvalidArgument);
  EXPECT_EQ(g.stats().frames, 1u);
  EXPECT_EQ(g.size(), 1u);
  idx = {2, 3};
  const FrameResult& r = g.push(idx.data(), dist.data(), 2, m.data());
  EXPECT_EQ(r.paths.at(0).length, 2u);  // the state before the failed pushes
}

// ---------------------------------------------------------------------------
// Naive reference: every node keeps its path explicitly (frames, distances,
// edge kinds, reconstruction distances, oldest first, at most w nodes); each
// push compares all k x k pairs and re-sums every candidate path: O(w k^2).

struct NaiveNode {
  std::vector<std::int64_t> frames;
  std::vector<double> dists;
  std::vector<int> kinds;  // incoming edge: 0 none, 1 temporal, 2 reconstructed
  std::vector<float> recd;
};

struct NaivePath {
  std::vector<std::int64_t> frames;
  double cost;
  std::size_t n_temporal, n_rec;
  bool reaches;
};

struct NaiveResult {
  std::vector<NaivePath> paths;
  bool triggered = false;
  std::size_t accepted = 0;
};

class NaiveGraph {
 public:
  NaiveGraph(const KinematicsView& kin, const std::vector<std::size_t>& sites, GraphConfig cfg)
      : kin_(kin), cfg_(cfg) {
    if (cfg_.min_path == 0) cfg_.min_path = cfg_.window;
    if (cfg_.accel_edges) rec_.emplace(kin, sites, std::vector<float>{}, cfg_.stencil);
  }

  double sum_of(const NaiveNode& n) const {
    double s = 0.0;
    for (std::size_t l = 0; l < n.frames.size(); ++l) {
      s += n.dists[l];
      if (l > 0) s += static_cast<double>(cfg_.reconstruction_cost_weight) * n.recd[l];
    }
    return s;
  }

  NaiveNode extend(const NaiveNode& from, std::int64_t frame, double dist, int kind,
                   float recd) const {
    NaiveNode n = from;
    n.frames.push_back(frame);
    n.dists.push_back(dist);
    n.kinds.push_back(kind);
    n.recd.push_back(recd);
    if (n.frames.size() > cfg_.window) {
      n.frames.erase(n.frames.begin());
      n.dists.erase(n.dists.begin());
      n.kinds.erase(n.kinds.begin());
      n.recd.erase(n.recd.begin());
    }
    return n;
  }

  /// The float separable distance of the library, pair by pair.
  float rec_distance(std::int64_t i, std::int64_t j, const std::vector<float>& mi,
                     const std::vector<float>& mj) const {
    const std::size_t C = rec_->n_components();
    std::vector<float> X(C), Y(C);
    rec_->prepare_sources(&i, 1, mi.data(), X.data(), 1);
    rec_->prepare_targets(&j, 1, mj.data(), Y.data(), 1);
    float d = 0.0f;
    for (std::size_t c = 0; c < C; ++c) {
      const float r = X[c] + Y[c];
      d += r * r;
    }
    return std::sqrt(d);
  }

  NaiveResult push(const std::vector<std::int64_t>& idx, const std::vector<float>& dist,
                   const std::vector<float>& measured) {
    NaiveResult res;
    const std::size_t k = idx.size();
    std::vector<NaiveNode> cur(k);
    std::vector<bool> linked(k, false);
    const bool has_prev = !cols_.empty() && !cols_.back().empty();
    for (std::size_t j = 0; j < k; ++j) {
      cur[j] = NaiveNode{{idx[j]}, {dist[j]}, {0}, {0.0f}};
      if (!has_prev) continue;
      const std::vector<NaiveNode>& prev = cols_.back();
      int best = -1;
      NaiveNode best_node;
      double best_sum = 0.0;
      for (std::size_t i = 0; i < prev.size(); ++i) {
        const std::int64_t fi = prev[i].frames.back();
        const std::int64_t step = idx[j] - fi;
        if (kin_.clip_index[fi] != kin_.clip_index[idx[j]] || step < 1 ||
            step > static_cast<std::int64_t>(cfg_.max_step))
          continue;
        NaiveNode cand = extend(prev[i], idx[j], dist[j], 1, 0.0f);
        const double s = sum_of(cand);
        bool better = best < 0;
        if (!better) {
          const std::int64_t fb = prev[static_cast<std::size_t>(best)].frames.back();
          if (cand.frames.size() != best_node.frames.size())
            better = cand.frames.size() > best_node.frames.size();
          else if (s != best_sum)
            better = s < best_sum;
          else
            better = fi < fb;  // then the lower slot: enumeration order
        }
        if (better) {
          best = static_cast<int>(i);
          best_node = cand;
          best_sum = s;
        }
      }
      if (best >= 0) {
        cur[j] = best_node;
        linked[j] = true;
      }
    }
    bool any = false;
    for (const auto& n : cur) any = any || n.frames.size() >= cfg_.min_path;
    if (cfg_.accel_edges && has_prev &&
        (cfg_.trigger == ReconstructionTrigger::kAlways || !any)) {
      const std::vector<NaiveNode>& prev = cols_.back();
      for (std::size_t j = 0; j < k; ++j) {
        if (linked[j]) continue;
        res.triggered = true;
        int best = -1;
        float bd = std::numeric_limits<float>::infinity();
        for (std::size_t i = 0; i < prev.size(); ++i) {
          const float d = rec_distance(prev[i].frames.back(), idx[j], meas_.back(), measured);
          if (d < bd) {
            bd = d;
            best = static_cast<int>(i);
          }
        }
        if (best >= 0 && bd < cfg_.threshold) {
          cur[j] = extend(prev[static_cast<std::size_t>(best)], idx[j], dist[j], 2, bd);
          ++res.accepted;
        }
      }
      for (const auto& n : cur) any = any || n.frames.size() >= cfg_.min_path;
    }
    // Ranking.
    std::vector<std::size_t> order;
    for (std::size_t j = 0; j < k; ++j)
      if (!any || cur[j].frames.size() >= cfg_.min_path) order.push_back(j);
    auto cost = [&](std::size_t j) {
      return sum_of(cur[j]) / static_cast<double>(cur[j].frames.size());
    };
    std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
      if (!any && cur[a].frames.size() != cur[b].frames.size())
        return cur[a].frames.size() > cur[b].frames.size();
      if (cost(a) != cost(b)) return cost(a) < cost(b);
      return a < b;
    });
    for (std::size_t r = 0; r < std::min(order.size(), cfg_.n_paths); ++r) {
      const NaiveNode& n = cur[order[r]];
      NaivePath p{n.frames, cost(order[r]), 0, 0, n.frames.size() >= cfg_.min_path};
      for (std::size_t l = 1; l < n.kinds.size(); ++l) (n.kinds[l] == 2 ? p.n_rec : p.n_temporal)++;
      res.paths.push_back(p);
    }
    cols_.push_back(cur);
    meas_.push_back(measured);
    if (cols_.size() > cfg_.window) {
      cols_.pop_front();
      meas_.pop_front();
    }
    return res;
  }

 private:
  KinematicsView kin_;
  GraphConfig cfg_;
  std::optional<AccelReconstructor> rec_;
  std::deque<std::vector<NaiveNode>> cols_;
  std::deque<std::vector<float>> meas_;
};

/// Random kinematics in clips of 10..40 frames.
Kin random_kin(std::size_t n_frames, std::size_t n_sites, std::uint32_t seed) {
  Kin k;
  k.sites = n_sites;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  std::int32_t c = 0;
  std::size_t left = 10 + rng() % 31;
  for (std::size_t n = 0; n < n_frames; ++n) {
    if (left-- == 0) {
      ++c;
      left = 10 + rng() % 31;
    }
    std::vector<float> p, q;
    for (std::size_t s = 0; s < n_sites; ++s) {
      p.insert(p.end(), {0.5f * u(rng), 0.5f * u(rng), 0.5f * u(rng)});
      float x = u(rng), y = u(rng), z = u(rng), w = u(rng);
      const float norm = std::sqrt(x * x + y * y + z * z + w * w) + 1e-3f;
      q.insert(q.end(), {x / norm, y / norm, z / norm, w / norm});
    }
    k.add(c, p, q, {2 * u(rng), 0.3f * u(rng), 2 * u(rng)}, 1.0f + 0.1f * u(rng), u(rng));
  }
  return k;
}

/// A random hit stream: a few trackers walk through the database with steps
/// of 1..3 (and jump now and then); the rest of each column is random. The
/// frames of a column are distinct; now and then a column is shorter or
/// empty.
struct HitStream {
  std::mt19937 rng;
  std::size_t n_frames, k;
  std::vector<std::int64_t> trackers;

  HitStream(std::size_t n, std::size_t k_max, std::uint32_t seed)
      : rng(seed), n_frames(n), k(k_max), trackers(4) {
    for (auto& t : trackers) t = static_cast<std::int64_t>(rng() % n);
  }

  void next(std::vector<std::int64_t>& idx, std::vector<float>& dist) {
    idx.clear();
    dist.clear();
    std::size_t size = k;
    const auto roll = rng() % 40;
    if (roll == 0) size = 0;
    else if (roll < 5) size = 1 + rng() % k;
    std::uniform_real_distribution<float> u(0.0f, 3.0f);
    auto add = [&](std::int64_t f) {
      if (idx.size() >= size || std::find(idx.begin(), idx.end(), f) != idx.end()) return;
      idx.push_back(f);
      dist.push_back(u(rng));
    };
    for (auto& t : trackers) {
      t += 1 + static_cast<std::int64_t>(rng() % 3);
      if (rng() % 25 == 0 || t >= static_cast<std::int64_t>(n_frames))
        t = static_cast<std::int64_t>(rng() % n_frames);
      add(t);
    }
    while (idx.size() < size) add(static_cast<std::int64_t>(rng() % n_frames));
  }
};

void expect_same(const FrameResult& r, const NaiveResult& n, int t) {
  ASSERT_EQ(r.paths.size(), n.paths.size()) << "push " << t;
  EXPECT_EQ(r.reconstruction_triggered, n.triggered) << "push " << t;
  EXPECT_EQ(r.reconstructed_edges, n.accepted) << "push " << t;
  for (std::size_t p = 0; p < n.paths.size(); ++p) {
    const GraphPath& a = r.paths[p];
    const NaivePath& b = n.paths[p];
    ASSERT_EQ(nodes_of(r, p), b.frames) << "push " << t << " path " << p;
    EXPECT_EQ(a.length, b.frames.size());
    EXPECT_NEAR(a.cost, b.cost, 1e-9 * (1.0 + b.cost)) << "push " << t << " path " << p;
    EXPECT_EQ(a.n_temporal, b.n_temporal) << "push " << t << " path " << p;
    EXPECT_EQ(a.n_reconstructed, b.n_rec) << "push " << t << " path " << p;
    EXPECT_EQ(a.reaches_min_path, b.reaches) << "push " << t << " path " << p;
  }
}

struct WrapCase {
  std::size_t window, min_path, max_step, n_paths;
  bool reconstruct;
  ReconstructionTrigger trigger;
  AccelStencil stencil;
  float threshold, lambda;
};

// Many pushes (the ring wraps ~100 times): the incremental graph equals the
// naive re-computation frame by frame, for windows 2..7, both triggers,
// both stencils, finite thresholds and lambda > 0.
TEST(NeighbourhoodGraph, RingBufferMatchesNaiveRecomputation) {
  const Kin db = random_kin(600, 3, 21);
  const std::vector<WrapCase> cases = {
      {2, 2, 3, 3, false, ReconstructionTrigger::kNoPathReachesMin, AccelStencil::kCentral,
       1e30f, 0.0f},
      {3, 3, 2, 4, true, ReconstructionTrigger::kNoPathReachesMin, AccelStencil::kCentral,
       900.0f, 0.0f},
      {5, 4, 3, 5, true, ReconstructionTrigger::kAlways, AccelStencil::kCentral, 800.0f, 0.01f},
      {7, 7, 3, 6, true, ReconstructionTrigger::kAlways, AccelStencil::kBackward, 1e30f, 0.003f},
      {6, 3, 1, 2, true, ReconstructionTrigger::kNoPathReachesMin, AccelStencil::kBackward,
       1000.0f, 0.0f},
      {4, 4, 3, 12, false, ReconstructionTrigger::kAlways, AccelStencil::kCentral, 1e30f, 0.0f},
  };
  for (std::size_t ci = 0; ci < cases.size(); ++ci) {
    const WrapCase& wc = cases[ci];
    SCOPED_TRACE("case " + std::to_string(ci));
    GraphConfig c;
    c.window = wc.window;
    c.min_path = wc.min_path;
    c.max_step = wc.max_step;
    c.n_paths = wc.n_paths;
    c.accel_edges = wc.reconstruct;
    c.trigger = wc.trigger;
    c.stencil = wc.stencil;
    c.threshold = wc.threshold;
    c.reconstruction_cost_weight = wc.lambda;
    const std::vector<std::size_t> sites = {2, 0};
    NeighbourhoodGraph g(db.view(), sites, {}, c);
    NaiveGraph naive(db.view(), sites, c);
    HitStream stream(db.clip.size(), 12, static_cast<std::uint32_t>(100 + ci));
    std::mt19937 rng(static_cast<std::uint32_t>(ci));
    std::uniform_real_distribution<float> u(-12.0f, 12.0f);
    std::vector<std::int64_t> idx;
    std::vector<float> dist;
    std::uint64_t triggered = 0, accepted = 0, temporal_edges = 0, rec_edges = 0;
    for (int t = 0; t < 500; ++t) {
      stream.next(idx, dist);
      std::vector<float> m(6);
      for (auto& v : m) v = u(rng);
      const FrameResult& r = g.push(idx.data(), dist.data(), idx.size(), m.data());
      const NaiveResult n = naive.push(idx, dist, m);
      expect_same(r, n, t);
      if (HasFatalFailure()) return;
      triggered += n.triggered ? 1 : 0;
      accepted += n.accepted;
      for (const auto& p : n.paths) {
        temporal_edges += p.n_temporal;
        rec_edges += p.n_rec;
      }
    }
    EXPECT_EQ(g.stats().frames, 500u);
    EXPECT_EQ(g.stats().reconstructed_frames, triggered);
    EXPECT_EQ(g.stats().reconstructed_edges, accepted);
    // The stream exercises what it should.
    EXPECT_GT(temporal_edges, 100u);
    if (wc.reconstruct) {
      EXPECT_GT(accepted, 50u);
      EXPECT_GT(rec_edges, 50u);
    }
  }
}

// push(const Hit*) is push(indices, distances); reset() starts afresh.
TEST(NeighbourhoodGraph, HitOverloadAndReset) {
  const Kin db = random_kin(300, 2, 4);
  GraphConfig c;
  c.window = 5;
  c.threshold = 900.0f;
  NeighbourhoodGraph a(db.view(), {0, 1}, {1.0f, 0.5f}, c);
  NeighbourhoodGraph b(db.view(), {0, 1}, {1.0f, 0.5f}, c);
  HitStream stream(300, 10, 9);
  std::vector<std::vector<std::int64_t>> all_idx;
  std::vector<std::vector<float>> all_dist;
  std::vector<float> m = {1, 9, 0, -2, 8, 1};
  for (int t = 0; t < 60; ++t) {
    std::vector<std::int64_t> idx;
    std::vector<float> dist;
    stream.next(idx, dist);
    all_idx.push_back(idx);
    all_dist.push_back(dist);
  }
  std::vector<std::vector<std::int64_t>> first;
  for (int t = 0; t < 60; ++t) {
    const auto& idx = all_idx[static_cast<std::size_t>(t)];
    const auto& dist = all_dist[static_cast<std::size_t>(t)];
    std::vector<Hit> hits;
    for (std::size_t s = 0; s < idx.size(); ++s) hits.push_back({idx[s], dist[s]});
    const FrameResult& ra = a.push(idx.data(), dist.data(), idx.size(), m.data());
    const FrameResult& rb = b.push(hits, m.data());
    ASSERT_EQ(ra.paths.size(), rb.paths.size());
    for (std::size_t p = 0; p < ra.paths.size(); ++p) EXPECT_EQ(nodes_of(ra, p), nodes_of(rb, p));
    first.push_back(ra.paths.empty() ? std::vector<std::int64_t>{} : nodes_of(ra, 0));
  }
  const auto stats = a.stats();
  a.reset();
  EXPECT_EQ(a.stats().frames, 0u);
  EXPECT_EQ(a.size(), 0u);
  EXPECT_TRUE(a.last().paths.empty());
  for (int t = 0; t < 60; ++t) {
    const auto& idx = all_idx[static_cast<std::size_t>(t)];
    const auto& dist = all_dist[static_cast<std::size_t>(t)];
    const FrameResult& r = a.push(idx.data(), dist.data(), idx.size(), m.data());
    EXPECT_EQ(r.paths.empty() ? std::vector<std::int64_t>{} : nodes_of(r, 0),
              first[static_cast<std::size_t>(t)]);
  }
  EXPECT_EQ(a.stats().reconstructed_edges, stats.reconstructed_edges);
  EXPECT_EQ(a.stats().reconstructed_paths, stats.reconstructed_paths);
}

// After warm-up (w + 1 pushes of the largest k) the state neither grows nor
// moves, and (glibc, no ASan) the heap stays the same size.
TEST(NeighbourhoodGraph, NoAllocationAfterWarmUp) {
  const Kin db = random_kin(2000, 4, 8);
  GraphConfig c;
  c.window = 8;
  c.trigger = ReconstructionTrigger::kAlways;
  NeighbourhoodGraph g(db.view(), {0, 1, 2, 3}, {}, c);
  const std::size_t k = 64;
  HitStream warm(2000, k, 1);
  std::vector<std::int64_t> idx;
  std::vector<float> dist;
  std::vector<float> m(12, 1.0f);
  for (std::size_t t = 0; t < c.window + 1; ++t) {
    warm.next(idx, dist);
    while (idx.size() < k) warm.next(idx, dist);  // full columns
    g.push(idx.data(), dist.data(), idx.size(), m.data());
  }
  // Pre-generate the rest so that the loop itself allocates nothing.
  HitStream stream(2000, k, 2);
  std::vector<std::vector<std::int64_t>> all_idx(2000);
  std::vector<std::vector<float>> all_dist(2000);
  for (std::size_t t = 0; t < all_idx.size(); ++t) stream.next(all_idx[t], all_dist[t]);
  const std::size_t bytes = g.state_bytes();
  const std::int64_t* nodes = g.last().nodes.data();
  EXPECT_GT(bytes, 0u);
#if SMC_HAVE_MALLINFO2
  const std::size_t heap = mallinfo2().uordblks;
#endif
  std::uint64_t edges = 0;
  for (std::size_t t = 0; t < all_idx.size(); ++t) {
    const FrameResult& r =
        g.push(all_idx[t].data(), all_dist[t].data(), all_idx[t].size(), m.data());
    edges += r.reconstructed_edges;
  }
#if SMC_HAVE_MALLINFO2
  EXPECT_EQ(mallinfo2().uordblks, heap);
#endif
  EXPECT_EQ(g.state_bytes(), bytes);
  EXPECT_EQ(g.last().nodes.data(), nodes);
  EXPECT_GT(edges, 0u);
}

}  // namespace
