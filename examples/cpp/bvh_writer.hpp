// A small BVH writer for the C++ examples: the file that
// python/sparsemocap/bvh.py's write_bvh writes for the same motion (same
// hierarchy, channels, intrinsic Euler angles in each node's rotation order,
// unwrapped over time, fixed decimals), so that reconstruct_stream's output
// matches `sparsemocap reconstruct`.
#pragma once

#include <cstddef>
#include <stdexcept>
#include <string>
#include <vector>

#include "sparsemocap/database.hpp"

namespace example {

/// A BVH file could not be written (or the motion cannot be written as BVH).
class BvhError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A motion on the skeleton of a database.
struct BvhMotion {
  double fps = 0.0;
  std::size_t n_frames = 0;
  std::vector<double> root_translation;  ///< [T, 3] metres
  std::vector<double> rotations;         ///< [T, J, 4] local, x y z w
};

/// Write `motion` on the skeleton of `db` to `path` (temporary file, then
/// renamed). `metres_per_unit`: 0.01 writes centimetres (the CLI's default);
/// `precision`: decimals of every number but the frame time.
void write_bvh(const std::string& path, const sparsemocap::Database& db, const BvhMotion& motion,
               double metres_per_unit = 0.01, int precision = 6);

/// Intrinsic Euler angles (radians) of a unit quaternion in `order` (a
/// permutation of "XYZ"): R = R_order[0](a0) R_order[1](a1) R_order[2](a2).
void euler_angles(const double* quat, const std::string& order, double* angles);

}  // namespace example
