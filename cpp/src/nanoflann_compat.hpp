// Private: the only file of the library that includes nanoflann. It hides the
// API differences between the nanoflann versions we build against:
//   - Debian's libnanoflann-dev 1.4.3 (NANOFLANN_VERSION 0x142, sic),
//   - 1.5.x – 1.7.x from FetchContent.
// What changed and matters here:
//   - 1.5 renamed SearchParams(checks, eps, sorted) to SearchParameters(eps, sorted)
//     (1.4's first argument is an ignored "checks", so SearchParams(0.5f) is
//     not eps = 0.5 there);
//   - the fourth template argument of KDTreeSingleIndexAdaptor (the row
//     index type) is called AccessorType in 1.4 and IndexType later; the
//     member typedef IndexType exists only from 1.6, and the metric's
//     default index type changed in 1.8. We spell out every template
//     argument (uint32_t rows) and never name those typedefs.
//   - 1.5.5 calls result.sort() at the end of findNeighbors when
//     SearchParameters::sorted (the default); our result set provides it.
// Checked: Debian 1.4.3, and 1.5.5 (as vendored by the napf sdist) with the
// KdTree tests. The metric and the result set are ours (see knn.cpp), which
// keeps the arithmetic identical across versions.
#pragma once

#include <cstddef>
#include <cstdint>

#include <nanoflann.hpp>

#ifndef NANOFLANN_VERSION
#error "nanoflann.hpp did not define NANOFLANN_VERSION"
#endif

namespace sparsemocap::detail::nf {

/// Index type of the rows inside the tree (we refuse n >= 2^32).
using RowIndex = std::uint32_t;

#if NANOFLANN_VERSION >= 0x150
using SearchParameters = nanoflann::SearchParameters;
/// Exact search: eps = 0.
inline SearchParameters exact_search() { return SearchParameters(0.0f); }
#else
using SearchParameters = nanoflann::SearchParams;
/// Exact search: checks (ignored), eps = 0.
inline SearchParameters exact_search() { return SearchParameters(32, 0.0f); }
#endif

/// Index parameters: only the leaf size (the build is single-threaded in
/// every version unless asked otherwise).
inline nanoflann::KDTreeSingleIndexAdaptorParams index_params(std::size_t leaf_size) {
  return nanoflann::KDTreeSingleIndexAdaptorParams(leaf_size);
}

/// The k-d tree over a dataset adaptor with a metric, dynamic dimension.
template <class Metric, class Dataset>
using KdIndex = nanoflann::KDTreeSingleIndexAdaptor<Metric, Dataset, -1, RowIndex>;

}  // namespace sparsemocap::detail::nf
