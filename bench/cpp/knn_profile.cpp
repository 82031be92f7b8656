// Profiling driver for sparsemocap::KdTree, for callgrind instruction counts
// and quick native timings of one query at a time, as the online step does.
//
//   knn_profile ROWS.f32 QUERIES.f32 K MODE [LEAF_SIZE] [REPEAT] [ROTATION] [OUT.txt]
//
// ROWS/QUERIES: raw files written by bench/search_data.py (uint64 n, uint64
// dim, then n*dim float32). MODE: "plain" (KdTree::query per frame), "warm"
// (KnnSession, seeded with the previous frame's hits), "batch", or "work"
// (KdTree::query_bounded without a budget, as the Reconstructor searches; with
// OUT, one line per query and repeat: the repeat, the time in us and the
// SearchWork breakdown "units nodes stages offers leaves kernel_runs", which
// bench/fit_work_units.py fits against the time). ROTATION:
// "auto" (default), "on" or "off" (KdTree::Rotation). The rows are searched
// unweighted: give rows already in the search space (search_data.py's
// *-feat4.f32 files are the Reconstructor's weighted features).
// Under callgrind, count only the searches:
//   valgrind --tool=callgrind --collect-atstart=no --toggle-collect='run_queries*'
//     (continued)  ./knn_profile rows.f32 queries.f32 256 plain
// Built with -DKNN_PROFILE_CALLGRIND (needs valgrind/callgrind.h), the
// instrumentation is switched on only around the queries, so under
// `valgrind --tool=callgrind --instr-atstart=no` the tree build runs several
// times faster (the counts are the same).
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "sparsemocap/knn.hpp"

#ifdef KNN_PROFILE_CALLGRIND
#include <valgrind/callgrind.h>
#else
#define CALLGRIND_START_INSTRUMENTATION
#define CALLGRIND_STOP_INSTRUMENTATION
#endif

namespace {

struct Matrix {
  std::uint64_t n = 0, dim = 0;
  std::vector<float> values;
};

Matrix load(const char* path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(std::string(path) + ": cannot be read");
  Matrix m;
  in.read(reinterpret_cast<char*>(&m.n), 8);
  in.read(reinterpret_cast<char*>(&m.dim), 8);
  m.values.resize(m.n * m.dim);
  in.read(reinterpret_cast<char*>(m.values.data()), static_cast<std::streamsize>(m.values.size() * 4));
  if (!in) throw std::runtime_error(std::string(path) + ": truncated");
  return m;
}

// Returns a checksum of the hits so that the work cannot be optimised away
// and plain/warm runs can be compared.
__attribute__((noinline)) std::uint64_t run_queries(const sparsemocap::KdTree& tree, const Matrix& q,
                                                    std::size_t k, const std::string& mode,
                                                    std::FILE* work_log, int pass) {
  std::uint64_t sum = 0;
  std::vector<sparsemocap::Hit> hits;
  if (mode == "batch") {
    hits = tree.query_batch(q.values.data(), q.n, k, 1);
    for (const auto& h : hits) sum = sum * 1000003u + static_cast<std::uint64_t>(h.index);
    return sum;
  }
  sparsemocap::KnnSession session(tree);
  for (std::uint64_t i = 0; i < q.n; ++i) {
    const float* row = q.values.data() + i * q.dim;
    if (mode == "work") {
      const auto a = std::chrono::steady_clock::now();
      const sparsemocap::SearchWork w = tree.query_bounded(row, k, hits, 0);
      const double us = 1e6 * std::chrono::duration<double>(std::chrono::steady_clock::now() - a).count();
      if (work_log != nullptr)
        std::fprintf(work_log, "%d %.3f %zu %zu %zu %zu %zu %zu\n", pass, us, w.units, w.nodes, w.stages, w.offers, w.leaves,
                     w.kernel_runs);
    } else if (mode == "warm") {
      session.query(row, k, hits);
    } else {
      tree.query(row, k, hits);
    }
    for (const auto& h : hits) sum = sum * 1000003u + static_cast<std::uint64_t>(h.index);
  }
  return sum;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 5) {
    std::fprintf(stderr, "usage: %s ROWS.f32 QUERIES.f32 K plain|warm|batch|work [LEAF_SIZE] [REPEAT] [auto|on|off] [OUT.txt]\n",
                 argv[0]);
    return 2;
  }
  const Matrix rows = load(argv[1]);
  const Matrix queries = load(argv[2]);
  const auto k = static_cast<std::size_t>(std::atoll(argv[3]));
  const std::string mode = argv[4];
  const std::size_t leaf = argc > 5 ? static_cast<std::size_t>(std::atoll(argv[5]))
                                    : sparsemocap::KdTree::kDefaultLeafSize;
  const int repeat = argc > 6 ? std::atoi(argv[6]) : 1;
  const std::string rot = argc > 7 ? argv[7] : "auto";
  const char* out_path = argc > 8 ? argv[8] : nullptr;
  if (mode != "plain" && mode != "warm" && mode != "batch" && mode != "work") {
    std::fprintf(stderr, "MODE must be plain, warm, batch or work, got %s\n", mode.c_str());
    return 2;
  }
  using Rotation = sparsemocap::KdTree::Rotation;
  if (rot != "auto" && rot != "on" && rot != "off") {
    std::fprintf(stderr, "ROTATION must be auto, on or off, got %s\n", rot.c_str());
    return 2;
  }
  const Rotation rotation = rot == "on" ? Rotation::kOn : rot == "off" ? Rotation::kOff : Rotation::kAuto;
  const auto t0 = std::chrono::steady_clock::now();
  const sparsemocap::KdTree tree(rows.values.data(), rows.n, rows.dim, {}, leaf, rotation);
  const auto t1 = std::chrono::steady_clock::now();
  std::uint64_t sum = 0;
  double best = 1e30;
  std::FILE* log = nullptr;
  if (mode == "work" && out_path != nullptr) {
    log = std::fopen(out_path, "w");
    if (log == nullptr) throw std::runtime_error(std::string(out_path) + ": cannot be written");
  }
  for (int r = 0; r < repeat; ++r) {
    const auto a = std::chrono::steady_clock::now();
    CALLGRIND_START_INSTRUMENTATION;
    sum = run_queries(tree, queries, k, mode, log, r);
    CALLGRIND_STOP_INSTRUMENTATION;
    const auto b = std::chrono::steady_clock::now();
    best = std::min(best, std::chrono::duration<double>(b - a).count());
  }
  if (log != nullptr) std::fclose(log);
  std::printf("rows %llu dim %llu queries %llu k %zu mode %s leaf %zu rotated %d: build %.1f ms, %.1f us/query, "
              "checksum %016llx\n",
              static_cast<unsigned long long>(rows.n), static_cast<unsigned long long>(rows.dim),
              static_cast<unsigned long long>(queries.n), k, mode.c_str(), leaf, tree.rotated() ? 1 : 0,
              1e3 * std::chrono::duration<double>(t1 - t0).count(), 1e6 * best / static_cast<double>(queries.n),
              static_cast<unsigned long long>(sum));
  return 0;
}
