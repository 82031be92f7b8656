// reconstruct_stream: replay a sensor recording through the online lazy
// neighbourhood graph of a motion database and print the best path of every
// frame. Uses the installed public API of sparsemocap only (Database,
// KdTree, NeighbourhoodGraph). See README.md beside this file.
//
//   reconstruct_stream DB_DIR RECORDING.csv [--sensors a,b,...] [--k 256]
//                      [--window 8] [--max-step 2] [--no-accel-reconstruction]
//
// Per frame: the reading of the chosen sensors (the last good sample of a
// sensor is held while it reports NaN), its k nearest database frames by the
// k-d tree, pushed into the graph with the reading as the measurement for
// the acceleration-reconstruction edges. Exit code 0 on success, 1 on an
// error (database, recording, ...), 2 on a usage error.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "recording_csv.hpp"
#include "sparsemocap/accel_reconstruction.hpp"
#include "sparsemocap/database.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/graph.hpp"
#include "sparsemocap/knn.hpp"
#include "sparsemocap/version.hpp"

namespace {

constexpr const char* kUsage =
    "usage: reconstruct_stream DB_DIR RECORDING.csv [options]\n"
    "\n"
    "Replays a sensor recording (CSV, format sparsemocap-recording 1) through the\n"
    "online lazy neighbourhood graph of the motion database DB_DIR and prints the\n"
    "best path of every frame, then the graph's counters and the time per frame.\n"
    "\n"
    "options:\n"
    "  --sensors a,b,...          sensors to search (default: every sensor of the\n"
    "                             recording that the database has a site for)\n"
    "  --k N                      nearest neighbours per frame (default 256)\n"
    "  --window N                 graph window w, >= 2 (default 8)\n"
    "  --max-step N               largest database step of a temporal edge (default 2)\n"
    "  --no-accel-reconstruction  temporal edges only (Tautges et al. 2011)\n"
    "  -h, --help                 show this help\n"
    "\n"
    "A sensor sample with a missing value (empty or nan) is replaced by the last\n"
    "good sample of that sensor; frames before every sensor has delivered one are\n"
    "printed with '-' and not searched.\n"
    "Exit code: 0 success, 1 error, 2 usage error.\n";

/// A bad command line (exit code 2).
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Options {
  std::string db_dir;
  std::string recording;
  std::vector<std::string> sensors;  ///< empty: the default
  std::size_t k = 256;
  std::size_t window = 8;
  std::size_t max_step = 2;
  bool reconstruct = true;
  bool help = false;
};

std::size_t parse_count(const std::string& option, const std::string& text, std::size_t min) {
  bool ok = !text.empty() && text.size() <= 18;
  for (char c : text) ok = ok && c >= '0' && c <= '9';
  const std::size_t value = ok ? static_cast<std::size_t>(std::strtoull(text.c_str(), nullptr, 10)) : 0;
  if (!ok || value < min) {
    throw UsageError(option + " needs an integer >= " + std::to_string(min) + ", got '" + text + "'");
  }
  return value;
}

std::vector<std::string> split_list(const std::string& option, const std::string& text) {
  std::vector<std::string> out;
  std::size_t start = 0;
  for (std::size_t i = 0; i <= text.size(); ++i) {
    if (i == text.size() || text[i] == ',') {
      std::string name = text.substr(start, i - start);
      if (name.empty()) throw UsageError(option + " needs comma-separated names, got '" + text + "'");
      if (std::find(out.begin(), out.end(), name) != out.end()) {
        throw UsageError(option + ": sensor '" + name + "' is given twice");
      }
      out.push_back(std::move(name));
      start = i + 1;
    }
  }
  return out;
}

Options parse_args(int argc, char** argv) {
  Options opt;
  std::vector<std::string> positional;
  for (int a = 1; a < argc; ++a) {
    std::string arg = argv[a];
    if (arg == "-h" || arg == "--help") {
      opt.help = true;
      return opt;
    }
    if (arg.size() < 2 || arg.compare(0, 2, "--") != 0) {
      positional.push_back(arg);
      continue;
    }
    std::string value;
    bool has_value = false;
    const std::size_t eq = arg.find('=');
    if (eq != std::string::npos) {
      value = arg.substr(eq + 1);
      arg = arg.substr(0, eq);
      has_value = true;
    }
    auto take_value = [&]() -> std::string {
      if (has_value) return value;
      if (a + 1 >= argc) throw UsageError(arg + " needs a value");
      return argv[++a];
    };
    if (arg == "--sensors") {
      opt.sensors = split_list(arg, take_value());
    } else if (arg == "--k") {
      opt.k = parse_count(arg, take_value(), 1);
    } else if (arg == "--window") {
      opt.window = parse_count(arg, take_value(), 2);
    } else if (arg == "--max-step") {
      opt.max_step = parse_count(arg, take_value(), 1);
    } else if (arg == "--no-accel-reconstruction" && !has_value) {
      opt.reconstruct = false;
    } else {
      throw UsageError("unknown option '" + std::string(argv[a]) + "'");
    }
  }
  if (positional.size() != 2) {
    throw UsageError("expected DB_DIR and RECORDING.csv, got " + std::to_string(positional.size()) +
                     " argument(s)");
  }
  opt.db_dir = positional[0];
  opt.recording = positional[1];
  return opt;
}

std::string join(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ",") + n;
  return out;
}

bool contains(const std::vector<std::string>& names, const std::string& name) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

/// The sensors to search: the requested ones (each must be in the recording
/// and the database) or every recording sensor that the database has.
std::vector<std::string> choose_sensors(const Options& opt, const example::Recording& rec,
                                        const sparsemocap::Database& db) {
  const auto& db_sites = db.site_names();
  if (opt.sensors.empty()) {
    std::vector<std::string> chosen;
    for (const auto& s : rec.sites) {
      if (contains(db_sites, s)) chosen.push_back(s);
    }
    if (chosen.empty()) {
      throw std::runtime_error(rec.path + ": none of the recording's sensors (" + join(rec.sites) +
                               ") is a site of the database (" + join(db_sites) + ")");
    }
    return chosen;
  }
  std::vector<std::string> lacking_rec, lacking_db;
  for (const auto& s : opt.sensors) {
    if (!contains(rec.sites, s)) lacking_rec.push_back(s);
    if (!contains(db_sites, s)) lacking_db.push_back(s);
  }
  if (!lacking_rec.empty()) {
    throw std::runtime_error(rec.path + ": the recording lacks sensor(s) " + join(lacking_rec) +
                             "; it has " + join(rec.sites));
  }
  if (!lacking_db.empty()) {
    throw std::runtime_error(db.path() + ": the database has no site " + join(lacking_db) +
                             "; it has " + join(db_sites));
  }
  return opt.sensors;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const std::size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  double m = v[mid];
  if (v.size() % 2 == 0) {
    m = (m + *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid))) / 2.0;
  }
  return m;
}

int run(const Options& opt) {
  const sparsemocap::Database db = sparsemocap::Database::open(opt.db_dir);
  const example::Recording rec = example::read_recording_csv(opt.recording);
  if (rec.kind != "specific_force") {
    throw std::runtime_error(rec.path + ": the recording holds '" + rec.kind +
                             "' signals; the database is searched with specific force (sensor "
                             "frame, gravity included): kind specific_force");
  }
  const std::vector<std::string> sensors = choose_sensors(opt, rec, db);
  const std::size_t n_db = db.n_frames();
  if (opt.k > n_db) {
    throw std::runtime_error("--k " + std::to_string(opt.k) + " exceeds the database's " +
                             std::to_string(n_db) + " frames");
  }
  if (std::abs(rec.fps - db.fps()) > 1e-6 * db.fps()) {
    std::fprintf(stderr,
                 "reconstruct_stream: warning: the recording is at %g Hz, the database at %g Hz; "
                 "samples are used as they come (no resampling)\n",
                 rec.fps, db.fps());
  }

  // Search: k-d tree over the chosen sensors' features (all weights 1).
  const std::size_t n_sensors = sensors.size();
  const std::size_t dim = 3 * n_sensors;
  std::vector<std::size_t> sites, columns;
  for (const auto& s : sensors) {
    sites.push_back(db.site_index(s));
    columns.push_back(static_cast<std::size_t>(
        std::find(rec.sites.begin(), rec.sites.end(), s) - rec.sites.begin()));
  }
  sparsemocap::KdTree tree = [&] {
    const std::vector<float> features = db.features(sensors);
    return sparsemocap::KdTree(features.data(), n_db, dim);
  }();

  // Graph over the database's sensor kinematics (the arrays stay mapped while db lives).
  sparsemocap::KinematicsView view;
  view.n_frames = n_db;
  view.n_sites = db.n_sites();
  view.clip_index = db.clip_index();
  view.site_positions = db.site_positions();
  view.site_orientations = db.site_orientations();
  view.root_velocity = db.root_velocity();
  view.root_height = db.root_height();
  view.root_yaw_rate = db.root_yaw_rate();
  view.fps = static_cast<float>(db.fps());
  sparsemocap::GraphConfig config;
  config.window = opt.window;
  config.max_step = opt.max_step;
  config.reconstruct = opt.reconstruct;
  config.n_paths = 1;  // only the best path is printed
  sparsemocap::NeighbourhoodGraph graph(view, sites, {}, config);

  std::printf("# reconstruct_stream (sparsemocap %s)\n", sparsemocap::version());
  std::printf("# database: %s (%zu frames at %g Hz, %zu clips)\n", db.path().c_str(), n_db, db.fps(),
              db.clips().size());
  std::printf("# recording: %s (%zu samples at %g Hz, sensors %s)\n", rec.path.c_str(), rec.n_samples(),
              rec.fps, join(rec.sites).c_str());
  std::printf("# sensors: %s; k=%zu window=%zu min_path=%zu max_step=%zu accel_reconstruction=%s\n",
              join(sensors).c_str(), opt.k, graph.config().window, graph.config().min_path,
              graph.config().max_step, opt.reconstruct ? "on" : "off");
  std::printf("# frame time cost length temporal reconstructed db_frame clip_frame clip\n");

  const std::int32_t* clip_index = db.clip_index();
  const std::int32_t* frame_index = db.frame_index();
  const auto& clips = db.clips();
  std::vector<float> last(dim, 0.0f);
  std::vector<char> has(n_sensors, 0);
  std::size_t ready = 0, held = 0, waiting = 0;
  std::vector<float> query(dim);
  std::vector<sparsemocap::Hit> hits;
  std::vector<double> seconds;
  seconds.reserve(rec.n_samples());

  for (std::size_t t = 0; t < rec.n_samples(); ++t) {
    for (std::size_t s = 0; s < n_sensors; ++s) {
      const double* v = rec.sample(t, columns[s]);
      if (std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2])) {
        for (int a = 0; a < 3; ++a) last[3 * s + a] = static_cast<float>(v[a]);
        if (!has[s]) ++ready;
        has[s] = 1;
      } else if (has[s]) {
        ++held;  // hold the last good sample of this sensor
      }
    }
    if (ready < n_sensors) {
      ++waiting;
      std::printf("%zu %.6f - - - - - - -\n", t, rec.times[t]);
      continue;
    }
    query = last;
    const auto t0 = std::chrono::steady_clock::now();
    tree.query(query.data(), opt.k, hits);
    const sparsemocap::FrameResult& result = graph.push(hits, query.data());
    const auto t1 = std::chrono::steady_clock::now();
    seconds.push_back(std::chrono::duration<double>(t1 - t0).count());

    if (result.paths.empty()) throw std::logic_error("the neighbourhood graph returned no path");
    const sparsemocap::GraphPath& best = result.paths[0];
    const std::int64_t newest = result.path_nodes(0)[best.length - 1];
    const auto row = static_cast<std::size_t>(newest);
    std::printf("%zu %.6f %.9g %zu %zu %zu %lld %d %s\n", t, rec.times[t], best.cost, best.length,
                best.n_temporal, best.n_reconstructed, static_cast<long long>(newest), frame_index[row],
                clips[static_cast<std::size_t>(clip_index[row])].name.c_str());
  }

  const sparsemocap::GraphStats& st = graph.stats();
  std::printf("# samples: %zu (searched %zu, waiting for a first sample %zu); held samples: %zu\n",
              rec.n_samples(), seconds.size(), waiting, held);
  std::printf("# graph stats: frames=%llu reconstructed_frames=%llu ratio=%.6f reconstructed_paths=%llu "
              "reconstructed_path_edges=%llu reconstructed_edges=%llu frames_reaching_min_path=%llu\n",
              static_cast<unsigned long long>(st.frames),
              static_cast<unsigned long long>(st.reconstructed_frames), st.ratio(),
              static_cast<unsigned long long>(st.reconstructed_paths),
              static_cast<unsigned long long>(st.reconstructed_path_edges),
              static_cast<unsigned long long>(st.reconstructed_edges),
              static_cast<unsigned long long>(st.frames_reaching_min_path));
  if (seconds.empty()) {
    std::fflush(stdout);
    std::vector<std::string> silent;
    for (std::size_t s = 0; s < n_sensors; ++s) {
      if (!has[s]) silent.push_back(sensors[s]);
    }
    throw std::runtime_error(rec.path + ": no frame was searched: sensor(s) " + join(silent) +
                             " never delivered a valid sample");
  }
  double total = 0.0, worst = 0.0;
  for (double s : seconds) total += s, worst = std::max(worst, s);
  std::printf("# time per frame (k-NN search + graph): median %.4f ms, mean %.4f ms, max %.4f ms\n",
              1e3 * median(seconds), 1e3 * total / static_cast<double>(seconds.size()), 1e3 * worst);
  if (std::fflush(stdout) != 0) throw std::runtime_error("cannot write the output");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Options opt;
  try {
    if (argc < 2) {
      std::fputs(kUsage, stderr);
      return 2;
    }
    opt = parse_args(argc, argv);
  } catch (const UsageError& e) {
    std::fprintf(stderr,
                 "reconstruct_stream: %s\n"
                 "usage: reconstruct_stream DB_DIR RECORDING.csv [options]  (--help for the options)\n",
                 e.what());
    return 2;
  }
  if (opt.help) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  try {
    return run(opt);
  } catch (const std::exception& e) {
    // sparsemocap::Error (DatabaseError, InvalidArgument, FormatError),
    // example::RecordingError "file:line: reason", and the checks of run().
    std::fflush(stdout);
    std::fprintf(stderr, "reconstruct_stream: error: %s\n", e.what());
  }
  return 1;
}
