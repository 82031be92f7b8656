// Forward kinematics of one pose (formulas in
// cpp/include/sparsemocap/skeleton_kinematics.hpp).
#include "sparsemocap/skeleton_kinematics.hpp"

#include <string>
#include <utility>

#include "sparsemocap/errors.hpp"

namespace sparsemocap {

SkeletonKinematics::SkeletonKinematics(std::vector<std::int64_t> parents, std::vector<double> offsets,
                                       std::vector<SiteDefinition> sites)
    : parents_(std::move(parents)), sites_(std::move(sites)) {
  const std::size_t n = parents_.size();
  if (n == 0) throw InvalidArgument("SkeletonKinematics: the skeleton has no nodes");
  if (parents_[0] != -1)
    throw InvalidArgument("SkeletonKinematics: node 0 must be the root (parent -1), got parent " +
                          std::to_string(parents_[0]));
  for (std::size_t j = 1; j < n; ++j)
    if (parents_[j] < 0 || static_cast<std::size_t>(parents_[j]) >= j)
      throw InvalidArgument("SkeletonKinematics: node " + std::to_string(j) + " has parent " +
                            std::to_string(parents_[j]) +
                            "; nodes must be topologically ordered (parent < node)");
  if (offsets.size() != 3 * n)
    throw InvalidArgument("SkeletonKinematics: " + std::to_string(offsets.size()) +
                          " offset values given for " + std::to_string(n) + " nodes (need 3 per node)");
  offsets_.resize(n);
  for (std::size_t j = 0; j < n; ++j) {
    for (std::size_t c = 0; c < 3; ++c)
      if (!std::isfinite(offsets[3 * j + c]))
        throw InvalidArgument("SkeletonKinematics: offset of node " + std::to_string(j) +
                              " is not finite");
    offsets_[j] = {offsets[3 * j], offsets[3 * j + 1], offsets[3 * j + 2]};
  }
  n_children_.assign(n, 0);
  for (std::size_t j = 1; j < n; ++j) ++n_children_[static_cast<std::size_t>(parents_[j])];
  for (std::size_t s = 0; s < sites_.size(); ++s) {
    SiteDefinition& site = sites_[s];
    if (site.joint >= n)
      throw InvalidArgument("SkeletonKinematics: site " + std::to_string(s) + " is on node " +
                            std::to_string(site.joint) + ", the skeleton has " + std::to_string(n) +
                            " nodes");
    const kin::Vec3 o = site.offset;
    if (!std::isfinite(o.x) || !std::isfinite(o.y) || !std::isfinite(o.z))
      throw InvalidArgument("SkeletonKinematics: offset of site " + std::to_string(s) + " is not finite");
    const kin::Quat m = site.mount;
    const double nm = std::sqrt(kin::dot(m, m));
    if (!std::isfinite(nm) || nm < 1e-9)
      throw InvalidArgument("SkeletonKinematics: mount of site " + std::to_string(s) +
                            " must be a finite non-zero quaternion");
    site.mount = {m.x / nm, m.y / nm, m.z / nm, m.w / nm};
  }
}

bool SkeletonKinematics::is_ancestor_or_self(std::size_t a, std::size_t j) const {
  if (a >= n_nodes() || j >= n_nodes()) return false;
  // Parents have smaller indices, so the walk up from j can stop below a.
  while (j > a) j = static_cast<std::size_t>(parents_[j]);
  return j == a;
}

std::vector<std::size_t> SkeletonKinematics::chain_to_root(std::size_t j) const {
  std::vector<std::size_t> chain;
  if (j >= n_nodes()) throw InvalidArgument("SkeletonKinematics: node " + std::to_string(j) + " out of range");
  for (;;) {
    chain.push_back(j);
    if (j == 0) break;
    j = static_cast<std::size_t>(parents_[j]);
  }
  return chain;
}

void SkeletonKinematics::forward(const kin::Quat* rotations, PoseKinematics& out) const {
  const std::size_t n = n_nodes();
  out.positions.resize(n);
  out.orientations.resize(n);
  out.orientations[0] = kin::normalised(rotations[0]);
  out.positions[0] = {0.0, 0.0, 0.0};
  for (std::size_t j = 1; j < n; ++j) {
    const auto p = static_cast<std::size_t>(parents_[j]);
    const kin::Quat& gp = out.orientations[p];
    out.positions[j] = out.positions[p] + kin::rotate(gp, offsets_[j]);
    out.orientations[j] = kin::normalised(gp * kin::normalised(rotations[j]));
  }
  out.site_positions.resize(sites_.size());
  out.site_orientations.resize(sites_.size());
  for (std::size_t s = 0; s < sites_.size(); ++s) {
    const SiteDefinition& site = sites_[s];
    const kin::Quat& g = out.orientations[site.joint];
    out.site_positions[s] = out.positions[site.joint] + kin::rotate(g, site.offset);
    out.site_orientations[s] = g * site.mount;
  }
}

void SkeletonKinematics::forward(const double* rotations, PoseKinematics& out) const {
  std::vector<kin::Quat> q(n_nodes());
  for (std::size_t j = 0; j < q.size(); ++j)
    q[j] = {rotations[4 * j], rotations[4 * j + 1], rotations[4 * j + 2], rotations[4 * j + 3]};
  forward(q.data(), out);
}

}  // namespace sparsemocap
