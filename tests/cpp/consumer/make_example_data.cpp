// Test data for the reconstruct_stream example (run by run_consumer.cmake):
//
//   make_example_data OUT_DIR
//
// writes OUT_DIR/db/ (a motion database of schema version 1, three clips of
// analytic sinusoidal site motions on a one-node skeleton, two sites
// "lwrist" and "rankle" with identity orientations, a static root),
// OUT_DIR/recording.csv (the database's own accelerations of clip 1, in the
// recording CSV format, with one missing lwrist sample to be held) and
// OUT_DIR/bad.csv (a recording with a bad number on line 7). Prints
// "replayed clip: <name> start=<row> length=<frames>".
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "sparsemocap/npy.hpp"

namespace {

constexpr double kFps = 30.0;
constexpr double kPi = 3.14159265358979323846;
constexpr double kOmega = 2.0 * kPi * 0.7;
constexpr int kSites = 2;
constexpr int kReplayed = 1;  // the clip written to recording.csv
constexpr int kMissing = 5;   // sample whose lwrist values are left empty

/// One coordinate: c + a sin(b t + phase).
struct Wave {
  double c, a, b, phase;
  double value(double t) const { return c + a * std::sin(b * t + phase); }
  double second_derivative(double t) const { return -a * b * b * std::sin(b * t + phase); }
};

struct Clip {
  const char* name;
  int length;
  Wave site[kSites][3];  // lwrist xyz, rankle xyz
};

const Clip kClips[] = {
    {"swing_a", 40,
     {{{0, 0.3, kOmega, 0}, {0.5, 0, 0, 0}, {0.1, 0, 0, 0}},
      {{0.1, 0, 0, 0}, {-0.9, 0, 0, 0}, {0, 0.2, 2 * kOmega, 0}}}},
    {"swing_b", 30,
     {{{0, 0.2, 1.5 * kOmega, kPi / 2}, {0.4, 0.1, kOmega, 0}, {0, 0, 0, 0}},
      {{0, 0.1, kOmega, 0}, {-0.9, 0, 0, 0}, {0, 0.3, kOmega, kPi / 2}}}},
    {"swing_c", 30,
     {{{0, 0.25, 2.5 * kOmega, 1}, {0.5, 0, 0, 0}, {0, 0.2, kOmega, kPi / 2}},
      {{0, 0, 0, 0}, {-0.9, 0.05, 3 * kOmega, 0}, {0, 0.1, kOmega, 0}}}},
};

void write_file(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error(path + ": cannot write");
}

/// A .npy file, format 1.0, C order, as NumPy writes it.
template <typename T>
std::string npy(const char* descr, const std::vector<std::int64_t>& shape, const std::vector<T>& data) {
  std::string header = std::string("{'descr': '") + descr + "', 'fortran_order': False, 'shape': " +
                       sparsemocap::format_shape(shape) + ", }";
  while ((10 + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::string out = "\x93NUMPY";
  out += '\x01';
  out += '\x00';
  out += static_cast<char>(header.size() & 0xFF);
  out += static_cast<char>((header.size() >> 8) & 0xFF);
  out += header;
  out.append(reinterpret_cast<const char*>(data.data()), data.size() * sizeof(T));
  return out;
}

std::string fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: make_example_data OUT_DIR\n");
    return 2;
  }
  try {
    const std::string out = argv[1];
    const std::string db = out + "/db";
    std::filesystem::create_directories(db);

    std::int64_t n = 0;
    for (const Clip& c : kClips) n += c.length;
    const std::int64_t S = kSites;
    std::vector<float> accel, free_accel, pos, ori, vel, height, yaw, rot, joints;
    std::vector<std::int32_t> clip_index, frame_index;
    std::vector<std::int64_t> starts;
    for (int ci = 0; ci < 3; ++ci) {
      const Clip& c = kClips[ci];
      starts.push_back(static_cast<std::int64_t>(clip_index.size()));
      for (int f = 0; f < c.length; ++f) {
        const double t = f / kFps;
        for (int s = 0; s < kSites; ++s) {
          for (int a = 0; a < 3; ++a) {
            const double pdd = c.site[s][a].second_derivative(t);
            pos.push_back(static_cast<float>(c.site[s][a].value(t)));
            free_accel.push_back(static_cast<float>(pdd));
            // identity sensor orientation: f = p'' - g, g = (0, -9.81, 0)
            accel.push_back(static_cast<float>(a == 1 ? pdd + 9.81 : pdd));
          }
          ori.insert(ori.end(), {0.0f, 0.0f, 0.0f, 1.0f});
        }
        vel.insert(vel.end(), {0.0f, 0.0f, 0.0f});
        height.push_back(1.0f);
        yaw.push_back(0.0f);
        rot.insert(rot.end(), {0.0f, 0.0f, 0.0f, 1.0f});
        joints.insert(joints.end(), {0.0f, 0.0f, 0.0f});
        clip_index.push_back(ci);
        frame_index.push_back(f);
      }
    }

    struct Entry {
      const char* name;
      const char* dtype;
      std::vector<std::int64_t> shape;
      std::string bytes;
    };
    const std::vector<Entry> arrays = {
        {"accelerations", "<f4", {n, S, 3}, npy("<f4", {n, S, 3}, accel)},
        {"free_accelerations", "<f4", {n, S, 3}, npy("<f4", {n, S, 3}, free_accel)},
        {"site_positions", "<f4", {n, S, 3}, npy("<f4", {n, S, 3}, pos)},
        {"site_orientations", "<f4", {n, S, 4}, npy("<f4", {n, S, 4}, ori)},
        {"root_velocity", "<f4", {n, 3}, npy("<f4", {n, 3}, vel)},
        {"root_height", "<f4", {n}, npy("<f4", {n}, height)},
        {"root_yaw_rate", "<f4", {n}, npy("<f4", {n}, yaw)},
        {"rotations", "<f4", {n, 1, 4}, npy("<f4", {n, 1, 4}, rot)},
        {"joint_positions", "<f4", {n, 1, 3}, npy("<f4", {n, 1, 3}, joints)},
        {"clip_index", "<i4", {n}, npy("<i4", {n}, clip_index)},
        {"frame_index", "<i4", {n}, npy("<i4", {n}, frame_index)},
    };

    std::ostringstream m;
    m << "{\n  \"format\": \"sparsemocap-database\",\n  \"schema_version\": 1,\n"
      << "  \"package_version\": \"test\",\n  \"fps\": 30.0,\n  \"n_frames\": " << n << ",\n"
      << "  \"sensor_step\": null,\n  \"gravity\": [0.0, -9.81, 0.0],\n"
      << "  \"skeleton\": {\"name\": \"one-node\", \"names\": [\"root\"], \"parents\": [-1], "
      << "\"offsets\": [[0, 0, 0]], \"rotation_orders\": [\"XYZ\"], \"is_end\": [false]},\n"
      << "  \"sites\": [\n"
      << "    {\"name\": \"lwrist\", \"joint\": \"root\", \"offset\": [0, 0, 0], \"mount\": [0, 0, 0, 1]},\n"
      << "    {\"name\": \"rankle\", \"joint\": \"root\", \"offset\": [0, 0, 0], \"mount\": [0, 0, 0, 1]}\n"
      << "  ],\n  \"clips\": [\n";
    for (int ci = 0; ci < 3; ++ci) {
      m << "    {\"name\": \"" << kClips[ci].name << "\", \"performer\": \"synthetic\", "
        << "\"motion_class\": \"swing\", \"start\": " << starts[ci] << ", \"length\": " << kClips[ci].length
        << "}" << (ci < 2 ? "," : "") << "\n";
    }
    m << "  ],\n  \"arrays\": {\n";
    for (std::size_t a = 0; a < arrays.size(); ++a) {
      const Entry& e = arrays[a];
      write_file(db + "/" + e.name + ".npy", e.bytes);
      m << "    \"" << e.name << "\": {\"file\": \"" << e.name << ".npy\", \"dtype\": \"" << e.dtype
        << "\", \"shape\": " << "[";
      for (std::size_t i = 0; i < e.shape.size(); ++i) m << (i ? ", " : "") << e.shape[i];
      m << "], \"sha256\": \"" << sparsemocap::sha256_hex(e.bytes.data(), e.bytes.size()) << "\"}"
        << (a + 1 < arrays.size() ? "," : "") << "\n";
    }
    m << "  }\n}\n";
    write_file(db + "/manifest.json", m.str());

    // The replayed clip's own accelerations as a recording.
    const Clip& c = kClips[kReplayed];
    std::ostringstream r;
    r << "# sparsemocap-recording 1\n# fps: 30\n# kind: specific_force\n# units: m/s^2\n"
      << "# source: make_example_data " << c.name << "\n"
      << "time,lwrist_x,lwrist_y,lwrist_z,rankle_x,rankle_y,rankle_z\n";
    for (int f = 0; f < c.length; ++f) {
      r << fmt(f / kFps);
      const std::size_t row = static_cast<std::size_t>(starts[kReplayed] + f);
      for (std::size_t v = 0; v < 3 * kSites; ++v) {
        r << ',';
        if (!(f == kMissing && v < 3)) r << fmt(accel[row * 3 * kSites + v]);
      }
      r << '\n';
    }
    write_file(out + "/recording.csv", r.str());
    write_file(out + "/bad.csv",
               "# sparsemocap-recording 1\n# fps: 30\n# kind: specific_force\n# units: m/s^2\n"
               "time,lwrist_x,lwrist_y,lwrist_z\n0,0,9.81,0\n0.0333,0,9.8l,0\n");
    std::printf("replayed clip: %s start=%lld length=%d\n", c.name,
                static_cast<long long>(starts[kReplayed]), c.length);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "make_example_data: %s\n", e.what());
    return 1;
  }
  return 0;
}
