// reconstruct_stream: full-body poses from a sensor recording, in C++:
// database + recording CSV -> BVH, through sparsemocap::Reconstructor (the
// same pipeline as `sparsemocap reconstruct`, with its defaults: the
// ReconstructorConfig ones). Uses the installed public API only. See
// README.md beside this file.
//
//   reconstruct_stream DB_DIR RECORDING.csv OUT.bvh [--sensors a,b,...]
//       [--k 1024] [--window 8] [--min-path M] [--max-step 2] [--blend 64]
//       [--mode select|optimise] [--smoothing causal|none] [--units cm]
//       [--no-accel-edges | --no-accel-reconstruction] [--no-orientation]
//       [--no-angular-velocity] [--orientation-weight W]
//       [--angular-velocity-weight W]
//
// Per frame: one Reconstructor::push of the chosen sensors' reading, with
// their orientations and angular velocities when the recording has them and
// they are used (a sample with a NaN input is held up to max_gap frames,
// then the sensor is dropped until it delivers again); a line with the best
// path; at the end the BVH, the graph's counters and the time per frame.
// Exit code 0 on success, 1 on an error (database, recording, ...), 2 on a usage error.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "bvh_writer.hpp"
#include "recording_csv.hpp"
#include "sparsemocap/database.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/reconstructor.hpp"
#include "sparsemocap/version.hpp"

namespace {

constexpr const char* kUsage =
    "usage: reconstruct_stream DB_DIR RECORDING.csv OUT.bvh [options]\n"
    "\n"
    "Reconstructs the full-body motion of a sensor recording (CSV, format\n"
    "sparsemocap-recording 1) from the motion database DB_DIR and writes it as\n"
    "BVH, as `sparsemocap reconstruct --db DB_DIR --input RECORDING.csv --out\n"
    "OUT.bvh` does; prints the best path of every frame, then the graph's\n"
    "counters and the time per frame. Defaults: those of the Reconstructor.\n"
    "\n"
    "options:\n"
    "  --sensors a,b,...          sensors to search (default: every sensor of the\n"
    "                             recording that the database has a site for)\n"
    "  --k N                      nearest neighbours per frame (default 1024)\n"
    "  --window N                 graph window w, >= 2 (default 8)\n"
    "  --min-path N               minimum path length M in [3, w] (default w)\n"
    "  --max-step N               largest database step of a temporal edge (default 2)\n"
    "  --blend N                  best paths whose poses are blended (default 64)\n"
    "  --mode select|optimise     pose synthesis (default select)\n"
    "  --smoothing causal|none    live smoothing (default causal)\n"
    "  --units U                  length unit of the BVH: m, cm, mm, inch or metres\n"
    "                             per unit (default cm)\n"
    "  --no-accel-edges           temporal edges only (Tautges et al. 2011); also\n"
    "                             spelt --no-accel-reconstruction\n"
    "  --no-orientation           ignore the recording's sensor orientations (by\n"
    "                             default a recording with orientation columns is\n"
    "                             searched with them: each sensor's orientation in\n"
    "                             the body heading frame, graph window 4)\n"
    "  --no-angular-velocity      ignore the recording's angular velocities (by\n"
    "                             default a recording with angular-velocity columns,\n"
    "                             a gyroscope's rates, is searched with them)\n"
    "  --orientation-weight W     scale of the orientation features (default 20)\n"
    "  --angular-velocity-weight W  scale of the angular-velocity features (default 4)\n"
    "  -h, --help                 show this help\n"
    "\n"
    "A missing sensor sample (empty or nan) is held for up to 5 frames, then the\n"
    "sensor leaves the search until it delivers again; with orientations or\n"
    "angular velocities a sample is missing when any of its inputs is. A used\n"
    "sensor with no orientation (angular velocity) in any frame turns that input\n"
    "off, with a warning.\n"
    "Exit code: 0 success, 1 error, 2 usage error.\n";

/// A bad command line (exit code 2).
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Options {
  std::string db_dir;
  std::string recording;
  std::string out;
  std::vector<std::string> sensors;  ///< empty: the default
  std::optional<std::size_t> k, window, min_path, max_step, blend;
  std::optional<std::string> mode, smoothing;
  std::string units = "cm";
  std::optional<double> orientation_weight, angular_velocity_weight;
  bool accel_edges = true;
  bool orientation = true;       ///< false: --no-orientation
  bool angular_velocity = true;  ///< false: --no-angular-velocity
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

double parse_positive(const std::string& option, const std::string& text) {
  char* end = nullptr;
  const double v = text.empty() ? 0.0 : std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size() || !(v > 0.0) || !std::isfinite(v)) {
    throw UsageError(option + " needs a positive number, got '" + text + "'");
  }
  return v;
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
    } else if (arg == "--min-path") {
      opt.min_path = parse_count(arg, take_value(), 2);
    } else if (arg == "--max-step") {
      opt.max_step = parse_count(arg, take_value(), 1);
    } else if (arg == "--blend") {
      opt.blend = parse_count(arg, take_value(), 1);
    } else if (arg == "--mode") {
      opt.mode = take_value();
      if (*opt.mode != "select" && *opt.mode != "optimise")
        throw UsageError("--mode needs select or optimise, got '" + *opt.mode + "'");
    } else if (arg == "--smoothing") {
      opt.smoothing = take_value();
      if (*opt.smoothing != "causal" && *opt.smoothing != "none")
        throw UsageError("--smoothing needs causal or none (zero-phase is offline: use the Python CLI), got '" +
                         *opt.smoothing + "'");
    } else if (arg == "--units") {
      opt.units = take_value();
    } else if ((arg == "--no-accel-edges" || arg == "--no-accel-reconstruction") && !has_value) {
      opt.accel_edges = false;
    } else if (arg == "--no-orientation" && !has_value) {
      opt.orientation = false;
    } else if (arg == "--no-angular-velocity" && !has_value) {
      opt.angular_velocity = false;
    } else if (arg == "--orientation-weight") {
      opt.orientation_weight = parse_positive(arg, take_value());
    } else if (arg == "--angular-velocity-weight") {
      opt.angular_velocity_weight = parse_positive(arg, take_value());
    } else {
      throw UsageError("unknown option '" + std::string(argv[a]) + "'");
    }
  }
  if (positional.size() != 3) {
    throw UsageError("expected DB_DIR, RECORDING.csv and OUT.bvh, got " + std::to_string(positional.size()) +
                     " argument(s)");
  }
  opt.db_dir = positional[0];
  opt.recording = positional[1];
  opt.out = positional[2];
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

/// A number as %g would print it, but exact for the short decimals of options (20, 4, 0.5).
std::string shortest_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.15g", v);
  return buf;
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

/// Metres per BVH unit (the Python CLI's units: m, cm, mm, inch or a number).
double metres_per_unit(const std::string& units) {
  if (units == "m") return 1.0;
  if (units == "cm") return 0.01;
  if (units == "mm") return 0.001;
  if (units == "inch") return 0.0254;
  char* end = nullptr;
  const double v = std::strtod(units.c_str(), &end);
  if (units.empty() || end != units.c_str() + units.size() || !(v > 0.0) || !std::isfinite(v))
    throw UsageError("--units needs m, cm, mm, inch or a positive number of metres, got '" + units + "'");
  return v;
}

/// The Reconstructor's config: its defaults for these sensors (the output
/// filter follows their number, as in Python), with the options given.
sparsemocap::ReconstructorConfig make_config(const Options& opt, const std::vector<std::string>& sensors) {
  sparsemocap::ReconstructorConfig cfg = sparsemocap::ReconstructorConfig::for_sensors(sensors);
  if (opt.k) cfg.k = *opt.k;
  if (opt.window) cfg.graph.window = *opt.window;
  if (opt.min_path) cfg.graph.min_path = *opt.min_path;
  if (opt.max_step) cfg.graph.max_step = *opt.max_step;
  if (opt.blend) {
    cfg.blend = *opt.blend;
    cfg.graph.n_paths = std::max(cfg.graph.n_paths, cfg.blend);  // as the Python CLI
  }
  if (opt.mode) cfg.mode = *opt.mode == "optimise" ? sparsemocap::PoseMode::kOptimise : sparsemocap::PoseMode::kSelect;
  if (opt.smoothing) cfg.smoothing = *opt.smoothing == "none" ? sparsemocap::Smoothing::kNone : sparsemocap::Smoothing::kCausal;
  cfg.graph.accel_edges = opt.accel_edges;
  if (opt.orientation_weight) cfg.orientation_weight = *opt.orientation_weight;
  if (opt.angular_velocity_weight) cfg.angular_velocity_weight = *opt.angular_velocity_weight;
  return cfg;
}

/// Python's repr() of a list of str, as in the Python warnings: ['a', 'b'].
std::string py_list(const std::vector<std::string>& names) {
  std::string out = "[";
  for (const auto& n : names) out += (out.size() > 1 ? ", '" : "'") + n + "'";
  return out + "]";
}

/// The used sensors (recording columns `columns`) whose `width` values of an
/// input are finite in no frame: `at(t, column)` gives them.
template <typename At>
std::vector<std::string> blank_sensors(const example::Recording& rec, const std::vector<std::string>& sensors,
                                       const std::vector<std::size_t>& columns, std::size_t width, At at) {
  std::vector<std::string> blank;
  for (std::size_t s = 0; s < sensors.size(); ++s) {
    bool any = false;
    for (std::size_t t = 0; t < rec.n_samples() && !any; ++t) {
      const double* v = at(t, columns[s]);
      any = std::all_of(v, v + width, [](double x) { return std::isfinite(x); });
    }
    if (!any) blank.push_back(sensors[s]);
  }
  return blank;
}

/// Whether an optional input is searched, and why not when it is not.
struct InputUse {
  bool used = false;
  std::string why_not;  ///< "" when used
};

int run(const Options& opt) {
  const double unit = metres_per_unit(opt.units);
  const sparsemocap::Database db = sparsemocap::Database::open(opt.db_dir);
  const example::Recording rec = example::read_recording_csv(opt.recording);
  if (rec.kind != "specific_force") {
    throw std::runtime_error(rec.path + ": the recording holds '" + rec.kind +
                             "' signals; the database is searched with specific force (sensor "
                             "frame, gravity included): kind specific_force");
  }
  const std::vector<std::string> sensors = choose_sensors(opt, rec, db);
  if (opt.k && *opt.k > db.n_frames()) {
    throw std::runtime_error("--k " + std::to_string(*opt.k) + " exceeds the database's " +
                             std::to_string(db.n_frames()) + " frames");
  }
  if (std::abs(rec.fps - db.fps()) > 1e-6 * db.fps()) {
    std::fprintf(stderr,
                 "reconstruct_stream: warning: the recording is at %g Hz, the database at %g Hz; "
                 "samples are used as they come (no resampling)\n",
                 rec.fps, db.fps());
  }
  sparsemocap::Reconstructor reconstructor(db, make_config(opt, sensors));
  const sparsemocap::ReconstructorConfig& cfg = reconstructor.config();

  const std::size_t n_sensors = sensors.size(), J = db.n_nodes(), T = rec.n_samples();
  std::vector<std::size_t> columns;
  for (const auto& s : sensors)
    columns.push_back(static_cast<std::size_t>(std::find(rec.sites.begin(), rec.sites.end(), s) - rec.sites.begin()));

  // The optional inputs, as `sparsemocap reconstruct` (Reconstructor.run's
  // _orientations / _angular_velocities): searched when the recording has
  // them, unless the option says not; a used sensor without any (e.g. a
  // plain accelerometer beside fused IMUs) would only be dropped as missing,
  // so the input is turned off with a warning.
  auto decide = [&](bool has, bool wanted, const char* option, std::size_t width, auto at, const char* noun,
                    const char* nouns) {
    InputUse use;
    if (!has) {
      use.why_not = "not in the recording";
    } else if (!wanted) {
      use.why_not = option;
    } else {
      const std::vector<std::string> blank = blank_sensors(rec, sensors, columns, width, at);
      if (blank.empty()) {
        use.used = true;
      } else {
        std::fprintf(stderr,
                     "reconstruct_stream: warning: recording %s: sensor(s) %s have no %s; searching without %s\n",
                     rec.path.c_str(), py_list(blank).c_str(), noun, nouns);
        use.why_not = "sensor(s) " + join(blank) + " have none";
      }
    }
    return use;
  };
  const InputUse orient = decide(
      rec.has_orientation, opt.orientation, "--no-orientation", 4,
      [&](std::size_t t, std::size_t c) { return rec.orientation(t, c); }, "orientation", "orientations");
  const InputUse gyro = decide(
      rec.has_angular_velocity, opt.angular_velocity, "--no-angular-velocity", 3,
      [&](std::size_t t, std::size_t c) { return rec.angular_velocity(t, c); }, "angular velocity",
      "angular velocities");

  std::printf("# reconstruct_stream (sparsemocap %s)\n", sparsemocap::version());
  std::printf("# database: %s (%zu frames at %g Hz, %zu clips)\n", db.path().c_str(), db.n_frames(), db.fps(),
              db.clips().size());
  std::printf("# recording: %s (%zu samples at %g Hz, sensors %s)\n", rec.path.c_str(), T, rec.fps,
              join(rec.sites).c_str());
  std::printf("# sensors: %s; k=%zu window=%zu min_path=%zu max_step=%zu n_paths=%zu blend=%zu mode=%s "
              "smoothing=%s accel_edges=%s\n",
              join(sensors).c_str(), cfg.k, cfg.graph.window,
              cfg.graph.min_path == 0 ? cfg.graph.window : cfg.graph.min_path, cfg.graph.max_step,
              cfg.graph.n_paths, cfg.blend, cfg.mode == sparsemocap::PoseMode::kOptimise ? "optimise" : "select",
              cfg.smoothing == sparsemocap::Smoothing::kCausal ? "causal" : "none", cfg.graph.accel_edges ? "on" : "off");
  auto describe = [](const InputUse& use) { return use.used ? std::string("on") : "off (" + use.why_not + ")"; };
  std::string inputs = "# inputs: acceleration; orientation: " + describe(orient);
  if (orient.used) {  // a stream with orientations has its own graph window
    inputs += " weight=" + shortest_number(cfg.orientation_weight) + " window=" +
              std::to_string(cfg.orientation_window != 0 ? cfg.orientation_window : cfg.graph.window);
  }
  inputs += "; angular velocity: " + describe(gyro);
  if (gyro.used) inputs += " weight=" + shortest_number(cfg.angular_velocity_weight);
  std::printf("%s\n", inputs.c_str());
  std::printf("# frame time cost length reconstructed db_frame clip_frame clip\n");

  const std::int32_t* clip_index = db.clip_index();
  const std::int32_t* frame_index = db.frame_index();
  const auto& clips = db.clips();
  example::BvhMotion motion;
  motion.fps = db.fps();
  motion.n_frames = T;
  motion.rotations.reserve(T * J * 4);
  motion.root_translation.reserve(3 * T);
  std::vector<double> reading(3 * n_sensors), quats(4 * n_sensors), rates(3 * n_sensors), seconds;
  auto finite = [](const double* v, std::size_t n) {
    return std::all_of(v, v + n, [](double x) { return std::isfinite(x); });
  };
  std::size_t missing = 0, drops = 0;
  for (std::size_t t = 0; t < T; ++t) {
    for (std::size_t s = 0; s < n_sensors; ++s) {
      const double* v = rec.sample(t, columns[s]);
      std::copy(v, v + 3, reading.begin() + static_cast<std::ptrdiff_t>(3 * s));
      bool ok = finite(v, 3);
      if (orient.used) {
        const double* q = rec.orientation(t, columns[s]);
        std::copy(q, q + 4, quats.begin() + static_cast<std::ptrdiff_t>(4 * s));
        ok = ok && finite(q, 4);
      }
      if (gyro.used) {
        const double* g = rec.angular_velocity(t, columns[s]);
        std::copy(g, g + 3, rates.begin() + static_cast<std::ptrdiff_t>(3 * s));
        ok = ok && finite(g, 3);
      }
      if (!ok) ++missing;
    }
    const auto t0 = std::chrono::steady_clock::now();
    const sparsemocap::FramePose& pose = reconstructor.push(reading.data(), orient.used ? quats.data() : nullptr,
                                                            gyro.used ? rates.data() : nullptr);
    seconds.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    for (const sparsemocap::SensorDrop& d : pose.dropped) {
      ++drops;
      std::fprintf(stderr,
                   "reconstruct_stream: warning: sensor '%s' missing for %zu frames: dropped from the search "
                   "until it delivers again\n",
                   sensors[d.sensor].c_str(), d.missing);
    }
    motion.rotations.insert(motion.rotations.end(), pose.rotations.begin(), pose.rotations.end());
    motion.root_translation.insert(motion.root_translation.end(), pose.root_translation.begin(),
                                   pose.root_translation.end());
    const auto row = static_cast<std::size_t>(pose.database_frames.at(0));
    std::printf("%zu %.6f %.9g %zu %d %zu %d %s\n", t, rec.times[t], pose.cost, pose.path_length,
                pose.reconstructed ? 1 : 0, row, frame_index[row],
                clips[static_cast<std::size_t>(clip_index[row])].name.c_str());
  }
  if (T == 0) throw std::runtime_error(rec.path + ": the recording has no samples");
  example::write_bvh(opt.out, db, motion, unit);

  const sparsemocap::ReconstructorStats st = reconstructor.stats();
  std::printf("# samples: %zu; missing samples: %zu; sensor drops: %zu\n", T, missing, drops);
  std::printf("# graph stats: frames=%llu reconstructed_frames=%llu ratio=%.6f reconstructed_paths=%llu "
              "reconstructed_path_edges=%llu reconstructed_edges=%llu frames_reaching_min_path=%llu\n",
              static_cast<unsigned long long>(st.graph.frames),
              static_cast<unsigned long long>(st.graph.reconstructed_frames), st.ratio(),
              static_cast<unsigned long long>(st.graph.reconstructed_paths),
              static_cast<unsigned long long>(st.graph.reconstructed_path_edges),
              static_cast<unsigned long long>(st.graph.reconstructed_edges),
              static_cast<unsigned long long>(st.graph.frames_reaching_min_path));
  double total = 0.0, worst = 0.0;
  for (double x : seconds) total += x, worst = std::max(worst, x);
  std::printf("# time per frame (Reconstructor::push): median %.4f ms, mean %.4f ms, max %.4f ms\n",
              1e3 * median(seconds), 1e3 * total / static_cast<double>(seconds.size()), 1e3 * worst);
  std::printf("# wrote %s (%zu frames, %zu nodes)\n", opt.out.c_str(), T, J);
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
                 "usage: reconstruct_stream DB_DIR RECORDING.csv OUT.bvh [options]  (--help for the options)\n",
                 e.what());
    return 2;
  }
  if (opt.help) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  try {
    return run(opt);
  } catch (const UsageError& e) {
    std::fprintf(stderr, "reconstruct_stream: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    // sparsemocap::Error (DatabaseError, InvalidArgument, SensorError,
    // ReconstructionError), example::RecordingError "file:line: reason",
    // example::BvhError, and the checks of run().
    std::fflush(stdout);
    std::fprintf(stderr, "reconstruct_stream: error: %s\n", e.what());
  }
  return 1;
}
