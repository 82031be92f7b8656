// Online lazy neighbourhood graph (OLNG) of Tautges et al. 2011 with the
// acceleration-reconstruction edges of Cui et al. 2017 (DESIGN.md 1.4,
// steps 2-4).
//
// Nodes and edges. Every sensor frame s^t brings a column of k nodes: the
// k-NN hits (database frame, distance to s^t). The window holds the last w
// columns. A temporal edge joins node i of column t-1 to node j of column t
// when both frames lie in the same clip and 1 <= j - i <= max_step (tempo
// variations). A reconstruction edge (accel_reconstruction.hpp) joins a node
// j that got no temporal edge to the node i of column t-1, of any clip,
// whose transition i -> j re-simulates accelerations closest to the
// readings, if that distance is below the threshold. Reconstruction runs at a
// frame only when, after temporal linking, no path ending in the new column
// has M nodes (the paper's rule; ReconstructionTrigger::kAlways runs it at
// every frame), and only for the nodes without a temporal edge.
//
// Paths and cost. Each node keeps the best path ending at it, found by
// dynamic programming over its predecessors in column t-1 only (lazy: the
// earlier columns are never revisited). A path is restricted to the window:
// at most w nodes; when extending a w-node path its oldest node (and the
// edge after it) drops out. Cost of a path of L nodes n_1..n_L:
//     c = ( sum_l dist(n_l) + lambda * sum_edges rec_dist(e) ) / L
// (the paper's mean distance when lambda = reconstruction_cost_weight = 0,
// the default; rec_dist is the reconstruction distance of a reconstruction
// edge, 0 for a temporal one). The best predecessor of a node maximises the
// resulting length L (capped at w) and, among equal lengths, minimises c;
// remaining ties go to the lower database index, then the lower hit slot.
// A reconstruction edge is chosen by the smallest reconstruction distance
// instead (its lower slot on ties).
//
// Result of a frame: the best n_paths paths ending in the new column that
// have >= M nodes, by cost (ties: lower hit slot). When none has M nodes, the
// longest paths are reported instead (by length, then cost, then slot) and
// flagged: reaches_min_path = false.
//
// State and memory. A ring of w + 1 columns (the w in the window and the one
// leaving, read once more for the node that drops out). Per node: database
// index, distance, clip, running sums (length, summed cost in double, count
// of reconstruction edges), the type and reconstruction distance of its
// incoming edge, and its back-pointer chain: the slots of its path's nodes
// in the w-1 previous columns (anc[0] is the back-pointer to the
// predecessor; the chain is the predecessor's shifted by one, a w-int copy,
// so a path is read back, and the dropping node found, without chasing
// pointers). Columns grow to the largest k seen and are then reused: after
// warm-up a push allocates nothing.
//
// Complexity per push, k hits, S sensors:
//   sort of the new column by database index           O(k log k) (reused as the
//                                                      "previous" column next push)
//   temporal edges: merge sweep of the two sorted      O(k + k e), e = candidates in
//   columns, window [j-max_step, j-1] per node         [j-max_step, j-1] (<= max_step
//                                                      per clip without duplicate hits)
//   DP update and chain copy                           O(k (e + w))
//   reconstruction, when triggered                     O(k S) preparation + O(k * k_r * S)
//                                                      pairs, k_r = nodes without a temporal
//                                                      edge (each pair is evaluated once)
//   result                                             O(k log n_paths + n_paths w)
// Memory: O((w + 1) k (w + 3 S)) bytes of small constant, see state_bytes().
//
// Not thread-safe: one graph per stream; a graph is movable, not copyable.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "sparsemocap/accel_reconstruction.hpp"
#include "sparsemocap/knn.hpp"

namespace sparsemocap {

/// When acceleration-reconstruction edges are computed.
enum class ReconstructionTrigger {
  /// The paper's rule: only at a frame where, after temporal linking, no path
  /// ending in the new column has min_path nodes.
  kNoPathReachesMin,
  /// At every frame (every node without a temporal predecessor).
  kAlways,
};

struct GraphConfig {
  std::size_t window = 8;    ///< w >= 2 columns
  std::size_t min_path = 0;  ///< M in [3, w] (M = 2 when w = 2); 0 means M = w
  std::size_t max_step = 2;  ///< temporal edge when 1 <= j - i <= max_step (>= 1), database frames
  std::size_t n_paths = 16;  ///< I >= 1 paths reported per frame
  bool accel_edges = true;   ///< acceleration-reconstruction edges; false: Tautges 2011 (temporal edges only)
  /// A reconstruction edge is accepted when its distance (m/s^2, the k-NN
  /// metric) is < threshold; +inf accepts the best one always.
  float threshold = std::numeric_limits<float>::infinity();
  ReconstructionTrigger trigger = ReconstructionTrigger::kNoPathReachesMin;
  AccelStencil stencil = AccelStencil::kCentral;
  /// lambda >= 0: weight of the reconstruction distance in the path cost.
  float reconstruction_cost_weight = 0.0f;
};

/// One reported path.
struct GraphPath {
  std::size_t offset = 0;           ///< first node in FrameResult::nodes
  std::size_t length = 0;           ///< nodes (<= window)
  double cost = 0.0;                ///< mean cost, see file comment
  std::size_t n_temporal = 0;       ///< temporal edges on the path (in the window)
  std::size_t n_reconstructed = 0;  ///< reconstruction edges on the path (in the window)
  bool reaches_min_path = false;    ///< length >= min_path
  std::size_t slot = 0;             ///< hit slot of its last node in the newest column
};

/// What a push produced. Owned by the graph and overwritten by the next
/// push or reset.
struct FrameResult {
  std::vector<GraphPath> paths;     ///< best first
  std::vector<std::int64_t> nodes;  ///< the paths' database frames, each oldest first
  bool any_reaches_min_path = false;
  bool reconstruction_triggered = false;   ///< reconstruction ran at this frame
  std::size_t reconstructed_edges = 0;     ///< reconstruction edges accepted at this frame
  std::size_t temporal_nodes = 0;          ///< nodes of the new column with a temporal edge

  /// Database frames of path p (paths[p].length values, oldest first).
  const std::int64_t* path_nodes(std::size_t p) const { return nodes.data() + paths[p].offset; }
};

/// Counters since construction or reset() (the paper's Table 1).
struct GraphStats {
  std::uint64_t frames = 0;                ///< pushes
  /// Frames where reconstruction was needed: the trigger held and at least
  /// one node had no temporal edge (with the paper's trigger this includes
  /// the first w - 2 frames after a reset, while no path can have M nodes).
  std::uint64_t reconstructed_frames = 0;
  std::uint64_t frames_with_reconstructed_edges = 0;  ///< ... and at least one edge accepted
  std::uint64_t reconstructed_edges = 0;   ///< reconstruction edges accepted, all nodes
  /// Frames whose best reported path contains at least one reconstruction
  /// edge (inside the window).
  std::uint64_t reconstructed_paths = 0;
  /// Sum over frames of the reconstruction edges on the frame's best path:
  /// a reconstruction edge stays on the best path for up to w - 1 frames, so
  /// this is the count comparable to the paper's "reconstructed paths"
  /// column (about w times its reconstructed frames).
  std::uint64_t reconstructed_path_edges = 0;
  std::uint64_t frames_reaching_min_path = 0;  ///< frames whose best path has >= M nodes

  /// reconstructed_frames / frames (0 before the first push).
  double ratio() const noexcept {
    return frames == 0 ? 0.0 : static_cast<double>(reconstructed_frames) / static_cast<double>(frames);
  }
};

class NeighbourhoodGraph {
 public:
  /// `kinematics`: clip_index is always needed; the sensor kinematics only
  /// when config.accel_edges. `sites` / `weights`: the query's sensors
  /// (indices into the view's sites, in query order) and their k-NN weights
  /// (empty = 1); with reconstruction off, `sites` only fixes the length of
  /// a reading and may be empty. Throws InvalidArgument on a bad config,
  /// view, site or weight.
  NeighbourhoodGraph(const KinematicsView& kinematics, std::vector<std::size_t> sites,
                     std::vector<float> weights, const GraphConfig& config);
  ~NeighbourhoodGraph();
  NeighbourhoodGraph(NeighbourhoodGraph&&) noexcept;
  NeighbourhoodGraph& operator=(NeighbourhoodGraph&&) noexcept;
  NeighbourhoodGraph(const NeighbourhoodGraph&) = delete;
  NeighbourhoodGraph& operator=(const NeighbourhoodGraph&) = delete;

  /// Push the k hits of s^t (indices into the database, distances to s^t)
  /// and the reading s^t itself (3 * n_sensors floats, the query vector;
  /// may be null when reconstruction is off). k may be 0 (no node). Throws
  /// InvalidArgument, before changing any state, for an index out of range,
  /// a negative or non-finite distance, or a missing / non-finite reading.
  const FrameResult& push(const std::int64_t* indices, const float* distances, std::size_t k,
                          const float* measured);
  /// As push() with the hits of KdTree::query().
  const FrameResult& push(const Hit* hits, std::size_t k, const float* measured);
  const FrameResult& push(const std::vector<Hit>& hits, const float* measured) {
    return push(hits.data(), hits.size(), measured);
  }

  /// Empties the window and the counters (memory is kept).
  void reset() noexcept;

  /// The result of the last push (empty before the first).
  const FrameResult& last() const noexcept;
  const GraphStats& stats() const noexcept;
  const GraphConfig& config() const noexcept;  ///< with min_path resolved
  std::size_t n_sensors() const noexcept;
  const std::vector<std::size_t>& sites() const noexcept;
  const std::vector<float>& weights() const noexcept;
  /// Columns currently in the window (<= window).
  std::size_t size() const noexcept;
  /// The acceleration model (null when reconstruction is off).
  const AccelReconstructor* reconstructor() const noexcept;
  /// Bytes reserved by the window state, scratch and result buffers
  /// (capacities, not sizes): constant after warm-up.
  std::size_t state_bytes() const noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sparsemocap
