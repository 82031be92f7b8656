// Read-only access to a motion database directory (docs/database-format.md,
// schema version 1) from C++, without Python.
//
// Database::open() reads manifest.json with a strict JSON parser, checks it,
// memory-maps every array (read-only) and checks each .npy header and file
// size against the manifest; with verify_checksums it also compares the
// SHA-256 of every .npy file (the whole file, as `sha256sum` prints it) with
// the manifest. Anything wrong throws DatabaseError "<file>: <reason>" and
// nothing is returned: a Database object is always complete.
//
// What is checked, beyond the format doc's list (missing manifest, format,
// schema_version, missing array, header dtype/shape/fortran_order against the
// manifest, file size against the header, SHA-256):
//   - manifest fields have the documented JSON types; fps > 0; n_frames >= 1;
//     sensor_step is a positive integer or null; gravity has 3 numbers;
//   - the skeleton has names (unique), parents (each -1 or another node, no
//     cycle), offsets [J][3], rotation_orders [J] and is_end [J];
//   - sites are unique names with joint, offset[3] and mount[4]; S = |sites|
//     (the 7 canonical sites for databases written by sparsemocap);
//   - each listed file is a plain file name inside the directory;
//   - the manifest shape equals the documented one ([N,S,3], [N,J,4], ...);
//   - clips tile the rows in table order (start = previous start + length);
//     clip_index[r] is the clip of row r and frame_index increases by 1
//     inside a clip (frames contiguous and in time order).
//
// Copies of a Database are cheap and share the mapped files, which live
// until the last copy is gone. All accessors are const and thread-safe.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "sparsemocap/accel_reconstruction.hpp"
#include "sparsemocap/skeleton_kinematics.hpp"

namespace sparsemocap {

/// One clip of the database: rows start … start + length − 1.
struct ClipInfo {
  std::string name;
  std::string performer;
  std::string motion_class;
  std::string source;       ///< mocap file it came from ("" if not recorded)
  double source_fps = 0.0;  ///< frame rate of the source file (0 if not recorded)
  std::int64_t start = 0;
  std::int64_t length = 0;
};

/// One sensor site (docs/database-format.md, "sites").
struct SiteInfo {
  std::string name;                   ///< canonical name, e.g. "lwrist"
  std::string joint;                  ///< skeleton node it is attached to
  std::array<double, 3> offset{};     ///< in the joint's frame, m
  std::array<double, 4> mount{};      ///< mounting rotation, x y z w
};

/// Element type of an array of the database.
enum class DType { kFloat32, kInt32 };

/// A typeless view of one array of the database (row-major, C order).
struct ArrayView {
  std::string name;                 ///< e.g. "accelerations"
  DType dtype = DType::kFloat32;
  std::vector<std::int64_t> shape;  ///< e.g. {N, S, 3}
  const void* data = nullptr;       ///< valid while a copy of the Database lives
  std::size_t size() const;         ///< number of elements
};

class Database {
 public:
  /// Names of the arrays of schema version 1, in the order of the format doc.
  static const std::vector<std::string>& array_names();

  /// Open the database in directory `dir` (see the file comment).
  /// Throws DatabaseError naming the file and the reason.
  static Database open(const std::string& dir, bool verify_checksums = false);

  const std::string& path() const noexcept;
  /// The manifest as read (for metadata this class does not expose).
  const std::string& manifest_json() const noexcept;

  int schema_version() const noexcept;
  const std::string& package_version() const noexcept;
  const std::string& created() const noexcept;  ///< "" when absent
  std::size_t n_frames() const noexcept;
  double fps() const noexcept;
  /// Half-width of the acceleration's central difference in source frames;
  /// 0 when the manifest has null.
  int sensor_step() const noexcept;
  std::array<double, 3> gravity() const noexcept;

  // Skeleton (J nodes).
  const std::string& skeleton_name() const noexcept;
  std::size_t n_nodes() const noexcept;
  const std::vector<std::string>& node_names() const noexcept;
  const std::vector<int>& node_parents() const noexcept;  ///< -1 for a root
  const std::vector<std::array<double, 3>>& node_offsets() const noexcept;
  const std::vector<std::string>& rotation_orders() const noexcept;
  const std::vector<bool>& node_is_end() const noexcept;
  /// ASF skeletons: the bone axis frame of each node, x y z w [J] (the
  /// manifest's skeleton.bone_axes; has_bone_axes() is false when it is null
  /// or absent, and bone_axes() is then empty).
  bool has_bone_axes() const noexcept;
  const std::vector<std::array<double, 4>>& bone_axes() const noexcept;
  /// ASF skeletons: the dof channel names of each node [J] (skeleton.dofs;
  /// has_dofs() is false when it is null or absent).
  bool has_dofs() const noexcept;
  const std::vector<std::vector<std::string>>& node_dofs() const noexcept;

  // Sensor sites (S of them).
  std::size_t n_sites() const noexcept;
  const std::vector<SiteInfo>& sites() const noexcept;
  const std::vector<std::string>& site_names() const noexcept;
  /// Position of a site in the S axis; throws InvalidArgument if unknown.
  std::size_t site_index(const std::string& name) const;

  // Clips.
  const std::vector<ClipInfo>& clips() const noexcept;
  /// The clip that holds row `frame` (InvalidArgument if out of range).
  std::size_t clip_of(std::size_t frame) const;

  /// Search features: rows [N, 3·|sites|] of accelerations.npy, sensors in
  /// the given order. Throws InvalidArgument for an empty list, an unknown
  /// or a repeated name.
  std::vector<float> features(const std::vector<std::string>& sites) const;

  // The arrays, row-major, valid while a copy of this Database lives.
  const float* accelerations() const noexcept;       ///< [N, S, 3] specific force, sensor frame
  const float* free_accelerations() const noexcept;  ///< [N, S, 3] gravity-free, heading frame
  const float* site_positions() const noexcept;      ///< [N, S, 3] relative to the root, heading frame
  const float* site_orientations() const noexcept;   ///< [N, S, 4] sensor -> heading, x y z w
  const float* root_velocity() const noexcept;       ///< [N, 3] heading frame
  const float* root_height() const noexcept;         ///< [N]
  const float* root_yaw_rate() const noexcept;       ///< [N] rad/s about +Y
  const float* rotations() const noexcept;           ///< [N, J, 4] local, x y z w
  const float* joint_positions() const noexcept;     ///< [N, J, 3] relative to the root, heading frame
  const std::int32_t* clip_index() const noexcept;   ///< [N]
  const std::int32_t* frame_index() const noexcept;  ///< [N]

  /// Any array by name (one of array_names()); InvalidArgument if unknown.
  ArrayView array(const std::string& name) const;

  /// The per-frame sensor kinematics that NeighbourhoodGraph (and
  /// AccelReconstructor) read, pointing into this database's mapped arrays:
  /// valid while a copy of this Database lives.
  KinematicsView kinematics_view() const noexcept;
  /// The skeleton (parents, rest offsets) with the given sensor sites, by
  /// name and in that order (empty = every site of the database), for
  /// PoseSolver and forward kinematics. Throws InvalidArgument for an
  /// unknown site name.
  SkeletonKinematics skeleton_kinematics(const std::vector<std::string>& sites = {}) const;
  /// Index of the skeleton node `name`; throws InvalidArgument if unknown.
  std::size_t node_index(const std::string& name) const;

 private:
  struct Impl;
  explicit Database(std::shared_ptr<const Impl> impl);
  std::shared_ptr<const Impl> impl_;
};

}  // namespace sparsemocap
