#include "sparsemocap/database.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <system_error>
#include <utility>

#include "json.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/npy.hpp"

namespace sparsemocap {

namespace {

using detail::json::Value;

constexpr const char* kFormatName = "sparsemocap-database";
constexpr int kSchemaVersion = 1;

// Array specification of schema version 1 (docs/database-format.md): dtype
// and trailing shape, 'S' = sites, 'J' = nodes.
struct ArraySpec {
  const char* name;
  DType dtype;
  const char* trailing;
};
constexpr ArraySpec kSpecs[] = {
    {"accelerations", DType::kFloat32, "S3"},  {"free_accelerations", DType::kFloat32, "S3"},
    {"site_positions", DType::kFloat32, "S3"}, {"site_orientations", DType::kFloat32, "S4"},
    {"root_velocity", DType::kFloat32, "3"},   {"root_height", DType::kFloat32, ""},
    {"root_yaw_rate", DType::kFloat32, ""},    {"rotations", DType::kFloat32, "J4"},
    {"joint_positions", DType::kFloat32, "J3"}, {"clip_index", DType::kInt32, ""},
    {"frame_index", DType::kInt32, ""},
};
constexpr std::size_t kNumArrays = sizeof(kSpecs) / sizeof(kSpecs[0]);

enum ArrayId : std::size_t {
  kAccelerations,
  kFreeAccelerations,
  kSitePositions,
  kSiteOrientations,
  kRootVelocity,
  kRootHeight,
  kRootYawRate,
  kRotations,
  kJointPositions,
  kClipIndex,
  kFrameIndex,
};

const char* dtype_str(DType t) { return t == DType::kFloat32 ? "<f4" : "<i4"; }

bool host_is_little_endian() {
  const std::uint16_t one = 1;
  return *reinterpret_cast<const std::uint8_t*>(&one) == 1;
}

std::string join_path(const std::string& dir, const std::string& file) {
  if (dir.empty()) return file;
  if (dir.back() == '/') return dir + file;
  return dir + "/" + file;
}

// Errors about the manifest's content: "<dir>/manifest.json: <where>: <reason>".
class ManifestChecker {
 public:
  explicit ManifestChecker(std::string file) : file_(std::move(file)) {}

  [[noreturn]] void fail(const std::string& where, const std::string& reason) const {
    throw DatabaseError(file_ + ": " + (where.empty() ? "" : where + ": ") + reason);
  }

  const Value& member(const Value& obj, const std::string& key, const std::string& where) const {
    const Value* v = obj.find(key);
    if (v == nullptr) fail(where, "field \"" + key + "\" missing");
    return *v;
  }
  static std::string sub(const std::string& where, const std::string& key) {
    return where.empty() ? key : where + "." + key;
  }
  static std::string idx(const std::string& where, std::size_t i) { return where + "[" + std::to_string(i) + "]"; }

  const Value::Object& object(const Value& v, const std::string& where) const {
    if (!v.is_object()) fail(where, std::string("expected an object, found ") + v.type_name());
    return v.as_object();
  }
  const Value::Array& array(const Value& v, const std::string& where) const {
    if (!v.is_array()) fail(where, std::string("expected an array, found ") + v.type_name());
    return v.as_array();
  }
  const Value::Array& array_n(const Value& v, std::size_t n, const std::string& where) const {
    const auto& a = array(v, where);
    if (a.size() != n) fail(where, "expected " + std::to_string(n) + " elements, found " + std::to_string(a.size()));
    return a;
  }
  const std::string& string(const Value& v, const std::string& where) const {
    if (!v.is_string()) fail(where, std::string("expected a string, found ") + v.type_name());
    return v.as_string();
  }
  double number(const Value& v, const std::string& where) const {
    if (!v.is_number()) fail(where, std::string("expected a number, found ") + v.type_name());
    return v.as_number();
  }
  std::int64_t integer(const Value& v, const std::string& where) const {
    if (!v.is_integer()) fail(where, std::string("expected an integer, found ") + v.type_name());
    return v.as_integer();
  }
  bool boolean(const Value& v, const std::string& where) const {
    if (!v.is_bool()) fail(where, std::string("expected true or false, found ") + v.type_name());
    return v.as_bool();
  }
  template <std::size_t N>
  std::array<double, N> numbers(const Value& v, const std::string& where) const {
    const auto& a = array_n(v, N, where);
    std::array<double, N> out{};
    for (std::size_t i = 0; i < N; ++i) out[i] = number(a[i], idx(where, i));
    return out;
  }

  const std::string& file() const { return file_; }

 private:
  std::string file_;
};

std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DatabaseError(path + ": cannot be read");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw DatabaseError(path + ": read error");
  return ss.str();
}

bool is_plain_file_name(const std::string& name) {
  return !name.empty() && name != "." && name != ".." && name.find('/') == std::string::npos &&
         name.find('\\') == std::string::npos && name.find('\0') == std::string::npos;
}

}  // namespace

// ---------------------------------------------------------------- Impl

struct Database::Impl {
  std::string path;
  std::string manifest_text;
  int schema_version = 0;
  std::string package_version;
  std::string created;
  std::size_t n_frames = 0;
  double fps = 0.0;
  int sensor_step = 0;
  std::array<double, 3> gravity{};

  std::string skeleton_name;
  std::vector<std::string> node_names;
  std::vector<int> node_parents;
  std::vector<std::array<double, 3>> node_offsets;
  std::vector<std::string> rotation_orders;
  std::vector<bool> node_is_end;
  bool has_bone_axes = false;
  std::vector<std::array<double, 4>> bone_axes;
  bool has_dofs = false;
  std::vector<std::vector<std::string>> dofs;

  std::vector<SiteInfo> sites;
  std::vector<std::string> site_names;
  std::vector<ClipInfo> clips;

  std::array<NpyArray, kNumArrays> arrays;
  std::array<std::vector<std::int64_t>, kNumArrays> shapes;

  const float* f32(ArrayId id) const { return static_cast<const float*>(arrays[id].data()); }
  const std::int32_t* i32(ArrayId id) const { return static_cast<const std::int32_t*>(arrays[id].data()); }

  void read_manifest(const ManifestChecker& mc, const Value& root);
  void open_arrays(const ManifestChecker& mc, const Value& root, bool verify);
  void check_rows(const ManifestChecker& mc) const;
};

void Database::Impl::read_manifest(const ManifestChecker& mc, const Value& root) {
  mc.object(root, "");
  // format and schema first: a file of another kind gets that message.
  const Value* format = root.find("format");
  if (format == nullptr || !format->is_string() || format->as_string() != kFormatName) {
    mc.fail("", std::string("not a sparsemocap database manifest (\"format\" is ") +
                    (format == nullptr ? "missing"
                                       : format->is_string() ? "\"" + format->as_string() + "\""
                                                             : std::string(format->type_name())) +
                    ", expected \"" + kFormatName + "\")");
  }
  const Value& schema = mc.member(root, "schema_version", "");
  if (!schema.is_integer() || schema.as_integer() != kSchemaVersion) {
    std::string found = schema.is_number() ? (schema.is_integer() ? std::to_string(schema.as_integer())
                                                                   : std::to_string(schema.as_number()))
                                           : std::string(schema.type_name());
    mc.fail("schema_version", "unsupported schema version " + found + "; this reader knows version " +
                                  std::to_string(kSchemaVersion) + " (rebuild the database)");
  }
  schema_version = kSchemaVersion;
  package_version = mc.string(mc.member(root, "package_version", ""), "package_version");
  if (const Value* c = root.find("created")) created = mc.string(*c, "created");

  fps = mc.number(mc.member(root, "fps", ""), "fps");
  if (!(fps > 0.0) || !std::isfinite(fps)) mc.fail("fps", "must be a positive number");
  const std::int64_t nf = mc.integer(mc.member(root, "n_frames", ""), "n_frames");
  if (nf < 1) mc.fail("n_frames", "must be at least 1, found " + std::to_string(nf));
  if (nf > std::numeric_limits<std::int32_t>::max()) mc.fail("n_frames", "too large for int32 row indices");
  n_frames = static_cast<std::size_t>(nf);
  const Value& step = mc.member(root, "sensor_step", "");
  if (!step.is_null()) {
    const std::int64_t s = mc.integer(step, "sensor_step");
    if (s < 1 || s > 1000000) mc.fail("sensor_step", "must be a positive integer or null");
    sensor_step = static_cast<int>(s);
  }
  gravity = mc.numbers<3>(mc.member(root, "gravity", ""), "gravity");

  // Skeleton.
  const Value& sk = mc.member(root, "skeleton", "");
  mc.object(sk, "skeleton");
  skeleton_name = mc.string(mc.member(sk, "name", "skeleton"), "skeleton.name");
  const auto& names = mc.array(mc.member(sk, "names", "skeleton"), "skeleton.names");
  if (names.empty()) mc.fail("skeleton.names", "the skeleton has no nodes");
  const std::size_t J = names.size();
  std::set<std::string> seen;
  for (std::size_t j = 0; j < J; ++j) {
    node_names.push_back(mc.string(names[j], ManifestChecker::idx("skeleton.names", j)));
    if (!seen.insert(node_names.back()).second) {
      mc.fail("skeleton.names", "node name \"" + node_names.back() + "\" appears twice");
    }
  }
  const auto& parents = mc.array_n(mc.member(sk, "parents", "skeleton"), J, "skeleton.parents");
  for (std::size_t j = 0; j < J; ++j) {
    const std::int64_t p = mc.integer(parents[j], ManifestChecker::idx("skeleton.parents", j));
    if (p < -1 || p >= static_cast<std::int64_t>(J) || p == static_cast<std::int64_t>(j)) {
      mc.fail(ManifestChecker::idx("skeleton.parents", j), "parent " + std::to_string(p) + " is not another node");
    }
    node_parents.push_back(static_cast<int>(p));
  }
  for (std::size_t j = 0; j < J; ++j) {  // no cycles: every chain reaches -1 within J steps
    int p = node_parents[j];
    std::size_t steps = 0;
    while (p != -1 && steps <= J) {
      p = node_parents[static_cast<std::size_t>(p)];
      ++steps;
    }
    if (p != -1) mc.fail("skeleton.parents", "node " + std::to_string(j) + " lies on a cycle of parents");
  }
  const auto& offsets = mc.array_n(mc.member(sk, "offsets", "skeleton"), J, "skeleton.offsets");
  for (std::size_t j = 0; j < J; ++j) {
    node_offsets.push_back(mc.numbers<3>(offsets[j], ManifestChecker::idx("skeleton.offsets", j)));
  }
  const auto& orders = mc.array_n(mc.member(sk, "rotation_orders", "skeleton"), J, "skeleton.rotation_orders");
  for (std::size_t j = 0; j < J; ++j) {
    rotation_orders.push_back(mc.string(orders[j], ManifestChecker::idx("skeleton.rotation_orders", j)));
  }
  const auto& ends = mc.array_n(mc.member(sk, "is_end", "skeleton"), J, "skeleton.is_end");
  for (std::size_t j = 0; j < J; ++j) node_is_end.push_back(mc.boolean(ends[j], ManifestChecker::idx("skeleton.is_end", j)));
  // Optional ASF fields (informational; null or absent otherwise).
  if (const Value* axes = sk.find("bone_axes"); axes != nullptr && !axes->is_null()) {
    const auto& rows = mc.array_n(*axes, J, "skeleton.bone_axes");
    for (std::size_t j = 0; j < J; ++j) bone_axes.push_back(mc.numbers<4>(rows[j], ManifestChecker::idx("skeleton.bone_axes", j)));
    has_bone_axes = true;
  }
  if (const Value* dv = sk.find("dofs"); dv != nullptr && !dv->is_null()) {
    const auto& rows = mc.array_n(*dv, J, "skeleton.dofs");
    for (std::size_t j = 0; j < J; ++j) {
      const std::string where = ManifestChecker::idx("skeleton.dofs", j);
      std::vector<std::string> channels;
      for (const Value& c : mc.array(rows[j], where)) channels.push_back(mc.string(c, where));
      dofs.push_back(std::move(channels));
    }
    has_dofs = true;
  }

  // Sites.
  const auto& site_list = mc.array(mc.member(root, "sites", ""), "sites");
  if (site_list.empty()) mc.fail("sites", "no sensor sites");
  for (std::size_t s = 0; s < site_list.size(); ++s) {
    const std::string where = ManifestChecker::idx("sites", s);
    mc.object(site_list[s], where);
    SiteInfo si;
    si.name = mc.string(mc.member(site_list[s], "name", where), where + ".name");
    si.joint = mc.string(mc.member(site_list[s], "joint", where), where + ".joint");
    si.offset = mc.numbers<3>(mc.member(site_list[s], "offset", where), where + ".offset");
    si.mount = mc.numbers<4>(mc.member(site_list[s], "mount", where), where + ".mount");
    if (std::find(site_names.begin(), site_names.end(), si.name) != site_names.end()) {
      mc.fail("sites", "site \"" + si.name + "\" appears twice");
    }
    site_names.push_back(si.name);
    sites.push_back(std::move(si));
  }

  // Clips: they tile the rows in table order.
  const auto& clip_list = mc.array(mc.member(root, "clips", ""), "clips");
  if (clip_list.empty()) mc.fail("clips", "no clips");
  std::int64_t next = 0;
  for (std::size_t c = 0; c < clip_list.size(); ++c) {
    const std::string where = ManifestChecker::idx("clips", c);
    const Value& cv = clip_list[c];
    mc.object(cv, where);
    ClipInfo ci;
    ci.name = mc.string(mc.member(cv, "name", where), where + ".name");
    ci.performer = mc.string(mc.member(cv, "performer", where), where + ".performer");
    ci.motion_class = mc.string(mc.member(cv, "motion_class", where), where + ".motion_class");
    if (const Value* src = cv.find("source")) ci.source = mc.string(*src, where + ".source");
    if (const Value* sf = cv.find("source_fps")) ci.source_fps = mc.number(*sf, where + ".source_fps");
    ci.start = mc.integer(mc.member(cv, "start", where), where + ".start");
    ci.length = mc.integer(mc.member(cv, "length", where), where + ".length");
    if (ci.length < 0) mc.fail(where + ".length", "negative clip length");
    if (ci.start != next) {
      mc.fail(where + ".start", "clip \"" + ci.name + "\" starts at row " + std::to_string(ci.start) +
                                    ", expected " + std::to_string(next) + " (clips must tile the rows in order)");
    }
    next = ci.start + ci.length;
    if (next > static_cast<std::int64_t>(n_frames)) break;  // reported below
    clips.push_back(std::move(ci));
  }
  if (next != static_cast<std::int64_t>(n_frames)) {
    mc.fail("clips", "the clips cover " + std::to_string(next) + " rows, n_frames is " + std::to_string(n_frames));
  }
  if (clips.size() > static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max())) {
    mc.fail("clips", "too many clips");
  }
}

void Database::Impl::open_arrays(const ManifestChecker& mc, const Value& root, bool verify) {
  const Value& table = mc.member(root, "arrays", "");
  mc.object(table, "arrays");
  const auto S = static_cast<std::int64_t>(sites.size());
  const auto J = static_cast<std::int64_t>(node_names.size());
  for (std::size_t a = 0; a < kNumArrays; ++a) {
    const ArraySpec& spec = kSpecs[a];
    const std::string where = std::string("arrays.") + spec.name;
    const Value* entry = table.find(spec.name);
    if (entry == nullptr) mc.fail("arrays", std::string("array \"") + spec.name + "\" is not listed");
    mc.object(*entry, where);

    std::vector<std::int64_t> expected{static_cast<std::int64_t>(n_frames)};
    for (const char* t = spec.trailing; *t; ++t) expected.push_back(*t == 'S' ? S : *t == 'J' ? J : *t - '0');

    const std::string& file = mc.string(mc.member(*entry, "file", where), where + ".file");
    if (!is_plain_file_name(file)) mc.fail(where + ".file", "\"" + file + "\" is not a plain file name");
    const std::string& dtype = mc.string(mc.member(*entry, "dtype", where), where + ".dtype");
    const auto& shape_list = mc.array(mc.member(*entry, "shape", where), where + ".shape");
    std::vector<std::int64_t> shape;
    for (std::size_t i = 0; i < shape_list.size(); ++i) {
      shape.push_back(mc.integer(shape_list[i], ManifestChecker::idx(where + ".shape", i)));
    }
    const std::string* sha = nullptr;
    if (verify) sha = &mc.string(mc.member(*entry, "sha256", where), where + ".sha256");
    if (dtype != dtype_str(spec.dtype) || shape != expected) {
      mc.fail(where, "listed as " + dtype + " " + format_shape(shape) + ", expected " + dtype_str(spec.dtype) + " " +
                         format_shape(expected));
    }

    const std::string fpath = join_path(path, file);
    try {
      arrays[a] = NpyArray::open(fpath);
    } catch (const FormatError& e) {
      throw DatabaseError(e.what());  // already "path: reason"
    } catch (const Error& e) {
      throw DatabaseError(std::string(e.what()) + " (array \"" + spec.name + "\" of the manifest)");
    }
    const NpyHeader& h = arrays[a].header();
    if (h.fortran_order) throw DatabaseError(fpath + ": stored in Fortran order; the format requires C order");
    if (h.descr != dtype || h.shape != shape) {
      throw DatabaseError(fpath + ": header says " + h.descr + " " + format_shape(h.shape) + ", manifest says " +
                          dtype + " " + format_shape(shape));
    }
    if (verify) {
      const std::string got = sha256_hex(arrays[a].file()->data(), arrays[a].file()->size());
      std::string want = *sha;
      std::transform(want.begin(), want.end(), want.begin(), [](char ch) {
        return static_cast<char>(ch >= 'A' && ch <= 'F' ? ch - 'A' + 'a' : ch);
      });
      if (got != want) {
        throw DatabaseError(fpath + ": SHA-256 mismatch (manifest " + *sha + ", file " + got +
                            "); the file was altered or damaged");
      }
    }
    shapes[a] = std::move(shape);
  }
}

void Database::Impl::check_rows(const ManifestChecker& mc) const {
  const std::int32_t* ci = i32(kClipIndex);
  const std::int32_t* fi = i32(kFrameIndex);
  const std::string cfile = arrays[kClipIndex].file()->path();
  const std::string ffile = arrays[kFrameIndex].file()->path();
  (void)mc;
  for (std::size_t c = 0; c < clips.size(); ++c) {
    const auto start = static_cast<std::size_t>(clips[c].start);
    const auto len = static_cast<std::size_t>(clips[c].length);
    for (std::size_t r = start; r < start + len; ++r) {
      if (ci[r] != static_cast<std::int32_t>(c)) {
        throw DatabaseError(cfile + ": row " + std::to_string(r) + " holds clip " + std::to_string(ci[r]) +
                            ", the manifest's clip table puts it in clip " + std::to_string(c) + " (\"" +
                            clips[c].name + "\")");
      }
      if (fi[r] < 0 || (r > start && fi[r] != fi[r - 1] + 1)) {
        throw DatabaseError(ffile + ": row " + std::to_string(r) + " holds frame " + std::to_string(fi[r]) +
                            "; frames of clip \"" + clips[c].name + "\" must be contiguous and in time order");
      }
    }
  }
}

// ---------------------------------------------------------------- Database

const std::vector<std::string>& Database::array_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> v;
    for (const auto& s : kSpecs) v.emplace_back(s.name);
    return v;
  }();
  return names;
}

Database::Database(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}

Database Database::open(const std::string& dir, bool verify_checksums) {
  if (!host_is_little_endian()) {
    throw DatabaseError(dir + ": this reader needs a little-endian machine (the arrays are little endian)");
  }
  auto impl = std::make_shared<Impl>();
  impl->path = dir;
  const std::string mpath = join_path(dir, "manifest.json");
  {
    std::error_code ec;
    if (!std::filesystem::is_directory(dir, ec)) {
      throw DatabaseError(dir + ": not a database directory (" +
                          (std::filesystem::exists(dir, ec) ? "not a directory" : "does not exist") + ")");
    }
    if (!std::filesystem::is_regular_file(mpath, ec)) {
      throw DatabaseError(mpath + ": missing; " + dir +
                          " is not a sparsemocap database (or its build was interrupted)");
    }
  }
  impl->manifest_text = read_text_file(mpath);
  Value root;
  try {
    root = detail::json::parse(impl->manifest_text, mpath);
  } catch (const FormatError& e) {
    throw DatabaseError(std::string(e.what()) + " (unreadable manifest)");
  }
  const ManifestChecker mc(mpath);
  impl->read_manifest(mc, root);
  impl->open_arrays(mc, root, verify_checksums);
  impl->check_rows(mc);
  return Database(std::move(impl));
}

const std::string& Database::path() const noexcept { return impl_->path; }
const std::string& Database::manifest_json() const noexcept { return impl_->manifest_text; }
int Database::schema_version() const noexcept { return impl_->schema_version; }
const std::string& Database::package_version() const noexcept { return impl_->package_version; }
const std::string& Database::created() const noexcept { return impl_->created; }
std::size_t Database::n_frames() const noexcept { return impl_->n_frames; }
double Database::fps() const noexcept { return impl_->fps; }
int Database::sensor_step() const noexcept { return impl_->sensor_step; }
std::array<double, 3> Database::gravity() const noexcept { return impl_->gravity; }

const std::string& Database::skeleton_name() const noexcept { return impl_->skeleton_name; }
std::size_t Database::n_nodes() const noexcept { return impl_->node_names.size(); }
const std::vector<std::string>& Database::node_names() const noexcept { return impl_->node_names; }
const std::vector<int>& Database::node_parents() const noexcept { return impl_->node_parents; }
const std::vector<std::array<double, 3>>& Database::node_offsets() const noexcept { return impl_->node_offsets; }
const std::vector<std::string>& Database::rotation_orders() const noexcept { return impl_->rotation_orders; }
const std::vector<bool>& Database::node_is_end() const noexcept { return impl_->node_is_end; }
bool Database::has_bone_axes() const noexcept { return impl_->has_bone_axes; }
const std::vector<std::array<double, 4>>& Database::bone_axes() const noexcept { return impl_->bone_axes; }
bool Database::has_dofs() const noexcept { return impl_->has_dofs; }
const std::vector<std::vector<std::string>>& Database::node_dofs() const noexcept { return impl_->dofs; }

std::size_t Database::n_sites() const noexcept { return impl_->sites.size(); }
const std::vector<SiteInfo>& Database::sites() const noexcept { return impl_->sites; }
const std::vector<std::string>& Database::site_names() const noexcept { return impl_->site_names; }

std::size_t Database::site_index(const std::string& name) const {
  const auto& names = impl_->site_names;
  const auto it = std::find(names.begin(), names.end(), name);
  if (it == names.end()) {
    std::string known;
    for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
    throw InvalidArgument("unknown sensor site \"" + name + "\"; the database has " + known);
  }
  return static_cast<std::size_t>(it - names.begin());
}

const std::vector<ClipInfo>& Database::clips() const noexcept { return impl_->clips; }

std::size_t Database::clip_of(std::size_t frame) const {
  if (frame >= impl_->n_frames) {
    throw InvalidArgument("frame " + std::to_string(frame) + " is out of range (the database has " +
                          std::to_string(impl_->n_frames) + " frames)");
  }
  return static_cast<std::size_t>(impl_->i32(kClipIndex)[frame]);
}

std::vector<float> Database::features(const std::vector<std::string>& sites) const {
  if (sites.empty()) throw InvalidArgument("features: no sensor sites given");
  std::vector<std::size_t> idx;
  for (const auto& s : sites) {
    const std::size_t i = site_index(s);
    if (std::find(idx.begin(), idx.end(), i) != idx.end()) {
      throw InvalidArgument("features: sensor site \"" + s + "\" is given twice");
    }
    idx.push_back(i);
  }
  const std::size_t N = impl_->n_frames, S = impl_->sites.size(), D = 3 * idx.size();
  const float* acc = accelerations();
  std::vector<float> out(N * D);
  for (std::size_t r = 0; r < N; ++r) {
    for (std::size_t k = 0; k < idx.size(); ++k) {
      const float* src = acc + (r * S + idx[k]) * 3;
      float* dst = out.data() + r * D + 3 * k;
      dst[0] = src[0];
      dst[1] = src[1];
      dst[2] = src[2];
    }
  }
  return out;
}

const float* Database::accelerations() const noexcept { return impl_->f32(kAccelerations); }
const float* Database::free_accelerations() const noexcept { return impl_->f32(kFreeAccelerations); }
const float* Database::site_positions() const noexcept { return impl_->f32(kSitePositions); }
const float* Database::site_orientations() const noexcept { return impl_->f32(kSiteOrientations); }
const float* Database::root_velocity() const noexcept { return impl_->f32(kRootVelocity); }
const float* Database::root_height() const noexcept { return impl_->f32(kRootHeight); }
const float* Database::root_yaw_rate() const noexcept { return impl_->f32(kRootYawRate); }
const float* Database::rotations() const noexcept { return impl_->f32(kRotations); }
const float* Database::joint_positions() const noexcept { return impl_->f32(kJointPositions); }
const std::int32_t* Database::clip_index() const noexcept { return impl_->i32(kClipIndex); }
const std::int32_t* Database::frame_index() const noexcept { return impl_->i32(kFrameIndex); }

std::size_t ArrayView::size() const {
  std::size_t n = 1;
  for (auto d : shape) n *= static_cast<std::size_t>(d);
  return n;
}

ArrayView Database::array(const std::string& name) const {
  for (std::size_t a = 0; a < kNumArrays; ++a) {
    if (name == kSpecs[a].name) {
      ArrayView v;
      v.name = name;
      v.dtype = kSpecs[a].dtype;
      v.shape = impl_->shapes[a];
      v.data = impl_->arrays[a].data();
      return v;
    }
  }
  throw InvalidArgument("unknown database array \"" + name + "\"");
}

}  // namespace sparsemocap
