// The views of a Database that the graph, the pose solver and the
// reconstructor need (database.hpp: kinematics_view, skeleton_kinematics),
// so that no caller fills them by hand.
#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "sparsemocap/database.hpp"
#include "sparsemocap/errors.hpp"

namespace sparsemocap {

KinematicsView Database::kinematics_view() const noexcept {
  KinematicsView v;
  v.n_frames = n_frames();
  v.n_sites = n_sites();
  v.clip_index = clip_index();
  v.site_positions = site_positions();
  v.site_orientations = site_orientations();
  v.root_velocity = root_velocity();
  v.root_height = root_height();
  v.root_yaw_rate = root_yaw_rate();
  v.fps = static_cast<float>(fps());
  return v;
}

std::size_t Database::node_index(const std::string& name) const {
  const auto& names = node_names();
  for (std::size_t j = 0; j < names.size(); ++j)
    if (names[j] == name) return j;
  throw InvalidArgument(path() + ": the skeleton has no node '" + name + "'");
}

SkeletonKinematics Database::skeleton_kinematics(const std::vector<std::string>& site_list) const {
  std::vector<std::int64_t> parents(node_parents().begin(), node_parents().end());
  std::vector<double> offsets;
  offsets.reserve(3 * n_nodes());
  for (const auto& o : node_offsets()) offsets.insert(offsets.end(), o.begin(), o.end());
  std::vector<SiteDefinition> defs;
  const std::vector<std::string>& names = site_list.empty() ? site_names() : site_list;
  for (const std::string& name : names) {
    const SiteInfo& s = sites()[site_index(name)];
    SiteDefinition d;
    d.joint = node_index(s.joint);
    d.offset = {s.offset[0], s.offset[1], s.offset[2]};
    d.mount = {s.mount[0], s.mount[1], s.mount[2], s.mount[3]};
    defs.push_back(d);
  }
  return SkeletonKinematics(std::move(parents), std::move(offsets), std::move(defs));
}

}  // namespace sparsemocap
