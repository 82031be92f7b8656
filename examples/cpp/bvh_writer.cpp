// See bvh_writer.hpp.
#include "bvh_writer.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <system_error>

namespace example {

namespace {

constexpr double kPi = 3.14159265358979323846;

/// Row-major rotation matrix of the unit quaternion q (x y z w).
void rotation_matrix(const double* q, double m[3][3]) {
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  const double x = q[0] / n, y = q[1] / n, z = q[2] / n, w = q[3] / n;
  m[0][0] = 1 - 2 * (y * y + z * z), m[0][1] = 2 * (x * y - z * w), m[0][2] = 2 * (x * z + y * w);
  m[1][0] = 2 * (x * y + z * w), m[1][1] = 1 - 2 * (x * x + z * z), m[1][2] = 2 * (y * z - x * w);
  m[2][0] = 2 * (x * z - y * w), m[2][1] = 2 * (y * z + x * w), m[2][2] = 1 - 2 * (x * x + y * y);
}

/// numpy.unwrap(angles, period=360) of one channel, in place.
void unwrap_degrees(std::vector<double>& a) {
  double correction = 0.0;
  for (std::size_t t = 1; t < a.size(); ++t) {
    const double d = a[t] - (a[t - 1] - correction);  // raw difference
    double dd = d + 180.0 - 360.0 * std::floor((d + 180.0) / 360.0) - 180.0;
    if (dd == -180.0 && d > 0.0) dd = 180.0;
    if (std::fabs(d) >= 180.0) correction += dd - d;
    a[t] += correction;
  }
}

/// numpy.round(v, precision) + 0.0 printed with "%.{precision}f".
std::string fixed(double v, int precision) {
  const double scale = std::pow(10.0, precision);
  const double r = std::nearbyint(v * scale) / scale + 0.0;
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", precision, r);
  return buf;
}

/// Python's repr of a float (the shortest text that reads back the same).
std::string shortest(double v) {
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  std::string s(buf, res.ptr);
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s;
}

bool valid_name(const std::string& name) {
  if (name.empty()) return false;
  for (char c : name)
    if (c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '{' || c == '}') return false;
  return true;
}

}  // namespace

void euler_angles(const double* quat, const std::string& order, double* angles) {
  int axis[3];
  for (int i = 0; i < 3; ++i) axis[i] = order[static_cast<std::size_t>(i)] - 'X';
  const int i = axis[0], j = axis[1], k = axis[2];
  // +1 for an even permutation of (X, Y, Z), -1 for an odd one
  const double e = ((j - i + 3) % 3 == 1) ? 1.0 : -1.0;
  double m[3][3];
  rotation_matrix(quat, m);
  const double s = std::clamp(e * m[i][k], -1.0, 1.0);
  angles[1] = std::asin(s);
  if (std::fabs(s) < 1.0 - 1e-12) {
    angles[0] = std::atan2(-e * m[j][k], m[k][k]);
    angles[2] = std::atan2(-e * m[i][j], m[i][i]);
  } else {  // gimbal lock: the third angle 0, as scipy does
    angles[2] = 0.0;
    angles[0] = std::atan2(e * m[k][j], m[j][j]);
  }
}

void write_bvh(const std::string& path, const sparsemocap::Database& db, const BvhMotion& motion,
               double metres_per_unit, int precision) {
  const std::size_t J = db.n_nodes(), T = motion.n_frames;
  if (T < 1) throw BvhError("cannot write a clip without frames to BVH");
  if (!(metres_per_unit > 0.0) || !std::isfinite(metres_per_unit))
    throw BvhError("metres per file unit must be positive");
  const auto& parents = db.node_parents();
  const auto& is_end = db.node_is_end();
  std::vector<std::vector<std::size_t>> children(J);
  for (std::size_t j = 1; j < J; ++j) children[static_cast<std::size_t>(parents[j])].push_back(j);

  std::ostringstream head;
  std::vector<std::vector<std::vector<double>>> blocks;  // per channel node: [channel][T]
  head << "HIERARCHY\n";
  auto fmt3 = [&](double a, double b, double c) {
    return fixed(a, precision) + " " + fixed(b, precision) + " " + fixed(c, precision);
  };
  // depth-first, children in index order (as bvh.py's _depth_first)
  struct Item {
    std::size_t node;
    bool close;
  };
  std::vector<Item> stack{{0, false}};
  std::size_t depth = 0;
  while (!stack.empty()) {
    const Item it = stack.back();
    stack.pop_back();
    const std::size_t j = it.node;
    if (it.close) {
      --depth;
      head << std::string(2 * depth, ' ') << "}\n";
      continue;
    }
    stack.push_back({j, true});
    for (auto c = children[j].rbegin(); c != children[j].rend(); ++c) stack.push_back({*c, false});
    const std::string pad(2 * depth, ' ');
    const bool site = j > 0 && is_end[j] && children[j].empty();
    const std::string& name = db.node_names()[j];
    if (site) {
      head << pad << "End Site\n";
    } else {
      if (!valid_name(name)) throw BvhError("node name '" + name + "' cannot be written to BVH");
      head << pad << (j == 0 ? "ROOT " : "JOINT ") << name << "\n";
    }
    head << pad << "{\n";
    const auto& o = db.node_offsets()[j];
    if (j == 0)
      head << pad << "  OFFSET " << fmt3(0.0, 0.0, 0.0) << "\n";
    else
      head << pad << "  OFFSET "
           << fmt3(o[0] / metres_per_unit, o[1] / metres_per_unit, o[2] / metres_per_unit) << "\n";
    if (!site) {
      std::string order = db.rotation_orders()[j];
      if (order.empty()) order = "ZXY";
      std::string sorted = order;
      std::sort(sorted.begin(), sorted.end());
      if (sorted != "XYZ") throw BvhError("node '" + name + "' has rotation order '" + order + "'");
      std::vector<std::vector<double>> ch(3, std::vector<double>(T));
      for (std::size_t t = 0; t < T; ++t) {
        double a[3];
        euler_angles(motion.rotations.data() + (t * J + j) * 4, order, a);
        for (int c = 0; c < 3; ++c) ch[static_cast<std::size_t>(c)][t] = a[c] * 180.0 / kPi;
      }
      for (auto& c : ch) unwrap_degrees(c);
      const std::string rot =
          std::string(1, order[0]) + "rotation " + order[1] + "rotation " + order[2] + "rotation";
      if (j == 0) {
        head << pad << "  CHANNELS 6 Xposition Yposition Zposition " << rot << "\n";
        std::vector<std::vector<double>> pos(3, std::vector<double>(T));
        for (std::size_t t = 0; t < T; ++t)
          for (std::size_t c = 0; c < 3; ++c) pos[c][t] = motion.root_translation[3 * t + c] / metres_per_unit;
        pos.insert(pos.end(), ch.begin(), ch.end());
        blocks.push_back(std::move(pos));
      } else {
        head << pad << "  CHANNELS 3 " << rot << "\n";
        blocks.push_back(std::move(ch));
      }
    }
    ++depth;
  }
  head << "MOTION\nFrames: " << T << "\nFrame Time: " << shortest(1.0 / motion.fps) << "\n";

  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) throw BvhError(path + ": cannot be written");
    out << head.str();
    std::string line;
    for (std::size_t t = 0; t < T; ++t) {
      line.clear();
      for (const auto& block : blocks)
        for (const auto& channel : block) {
          if (!line.empty()) line += ' ';
          line += fixed(channel[t], precision);
        }
      line += '\n';
      out << line;
    }
    out.close();
    if (!out) {
      std::remove(tmp.c_str());
      throw BvhError(path + ": write error");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw BvhError(path + ": cannot be written (rename failed)");
  }
}

}  // namespace example
