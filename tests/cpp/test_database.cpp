// sparsemocap::Database against tiny databases written here per
// docs/database-format.md, and every refusal the format doc asks for.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "sparsemocap/database.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/npy.hpp"

namespace {

namespace fs = std::filesystem;
using sparsemocap::Database;
using sparsemocap::DatabaseError;

const std::vector<std::string> kSites = {"lwrist", "rwrist", "lankle", "rankle", "head", "chest", "pelvis"};

struct TestArray {
  std::string descr;               // "<f4" or "<i4"
  std::vector<std::int64_t> shape;
  std::vector<std::uint8_t> data;  // raw little-endian bytes
};

std::vector<std::uint8_t> npy_file(const TestArray& a, bool fortran = false) {
  std::string dict = "{'descr': '" + a.descr + "', 'fortran_order': " + (fortran ? "True" : "False") +
                     ", 'shape': " + sparsemocap::format_shape(a.shape) + ", }";
  while ((10 + dict.size() + 1) % 64 != 0) dict += ' ';
  dict += '\n';
  std::string head = "\x93NUMPY";
  head += '\x01';
  head += '\x00';
  head += static_cast<char>(dict.size() & 0xFF);
  head += static_cast<char>(dict.size() >> 8);
  head += dict;
  std::vector<std::uint8_t> out(head.begin(), head.end());
  out.insert(out.end(), a.data.begin(), a.data.end());
  return out;
}

template <class T>
std::vector<std::uint8_t> bytes_of(const std::vector<T>& v) {
  std::vector<std::uint8_t> b(v.size() * sizeof(T));
  if (!v.empty()) std::memcpy(b.data(), v.data(), b.size());
  return b;
}

std::string json_shape(const std::vector<std::int64_t>& s) {
  std::string out = "[";
  for (std::size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
  return out + "]";
}

// A database of 5 frames, 2 clips (3 + 2 rows), 3 nodes, 7 sites. Every value
// is a distinct function of its position so that reads can be checked.
class TinyDb {
 public:
  explicit TinyDb(fs::path dir) : dir_(std::move(dir)) {
    const std::int64_t N = 5, S = 7, J = 3;
    auto f32 = [](std::vector<std::int64_t> shape, float base) {
      std::size_t n = 1;
      for (auto d : shape) n *= static_cast<std::size_t>(d);
      std::vector<float> v(n);
      for (std::size_t i = 0; i < n; ++i) v[i] = base + 0.5f * static_cast<float>(i);
      return TestArray{"<f4", shape, bytes_of(v)};
    };
    arrays["accelerations"] = f32({N, S, 3}, 0.0f);
    arrays["free_accelerations"] = f32({N, S, 3}, 1000.0f);
    arrays["site_positions"] = f32({N, S, 3}, 2000.0f);
    arrays["site_orientations"] = f32({N, S, 4}, 3000.0f);
    arrays["root_velocity"] = f32({N, 3}, 4000.0f);
    arrays["root_height"] = f32({N}, 5000.0f);
    arrays["root_yaw_rate"] = f32({N}, 6000.0f);
    arrays["rotations"] = f32({N, J, 4}, 7000.0f);
    arrays["joint_positions"] = f32({N, J, 3}, 8000.0f);
    arrays["clip_index"] = TestArray{"<i4", {N}, bytes_of(std::vector<std::int32_t>{0, 0, 0, 1, 1})};
    arrays["frame_index"] = TestArray{"<i4", {N}, bytes_of(std::vector<std::int32_t>{0, 1, 2, 0, 1})};
    order = {"accelerations", "free_accelerations", "site_positions", "site_orientations", "root_velocity",
             "root_height", "root_yaw_rate", "rotations", "joint_positions", "clip_index", "frame_index"};
  }

  std::string manifest() const {
    std::ostringstream m;
    m << "{\n \"format\": \"sparsemocap-database\",\n \"schema_version\": 1,\n"
      << " \"package_version\": \"0.1.0\",\n \"created\": \"2026-12-13T04:00:00Z\",\n"
      << " \"fps\": 30.0,\n \"n_frames\": 5,\n \"sensor_step\": 2,\n \"gravity\": [0.0, -9.81, 0.0],\n"
      << " \"skeleton\": {\"name\": \"tiny\", \"names\": [\"root\", \"spine\", \"head\"], \"parents\": [-1, 0, 1],\n"
      << "   \"offsets\": [[0, 0, 0], [0, 0.1, 0], [0, 0.2, 0]], \"rotation_orders\": [\"XYZ\", \"XYZ\", \"XYZ\"],\n"
      << "   \"is_end\": [false, false, true]},\n \"sites\": [";
    for (std::size_t s = 0; s < kSites.size(); ++s) {
      m << (s ? ",\n  " : "\n  ") << "{\"name\": \"" << kSites[s] << "\", \"joint\": \"spine\", \"offset\": [0.0, "
        << s << ", 0.0], \"mount\": [0, 0, 0, 1]}";
    }
    m << "],\n \"clips\": [\n"
      << "  {\"name\": \"walk\", \"performer\": \"bd\", \"motion_class\": \"walk\", \"source\": \"a/walk.amc\","
      << " \"source_fps\": 120.0, \"start\": 0, \"length\": 3},\n"
      << "  {\"name\": \"jump\", \"performer\": \"mm\", \"motion_class\": \"jump\", \"source\": \"b/jump.bvh\","
      << " \"source_fps\": 60.0, \"start\": 3, \"length\": 2}],\n \"arrays\": {";
    bool first = true;
    for (const auto& name : order) {
      const TestArray& a = arrays.at(name);
      const auto file = npy_file(a, fortran.count(name) > 0);
      m << (first ? "\n" : ",\n") << "  \"" << name << "\": {\"file\": \"" << name << ".npy\", \"dtype\": \""
        << a.descr << "\", \"shape\": " << json_shape(a.shape)
        << ", \"sha256\": \"" << sparsemocap::sha256_hex(file.data(), file.size()) << "\"}";
      first = false;
    }
    m << "}\n}\n";
    return m.str();
  }

  // Write the arrays and the manifest; `edit` may change the manifest text.
  std::string write(const std::function<void(std::string&)>& edit = {}) const {
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    for (const auto& name : order) {
      const auto file = npy_file(arrays.at(name), fortran.count(name) > 0);
      std::ofstream(dir_ / (name + ".npy"), std::ios::binary)
          .write(reinterpret_cast<const char*>(file.data()), static_cast<std::streamsize>(file.size()));
    }
    std::string m = manifest();
    if (edit) edit(m);
    std::ofstream(dir_ / "manifest.json", std::ios::binary) << m;
    return dir_.string();
  }

  std::map<std::string, TestArray> arrays;
  std::vector<std::string> order;
  std::map<std::string, bool> fortran;

 private:
  fs::path dir_;
};

void replace_once(std::string& s, const std::string& from, const std::string& to) {
  const auto at = s.find(from);
  ASSERT_NE(at, std::string::npos) << "test bug: '" << from << "' not in the manifest";
  s.replace(at, from.size(), to);
}

class DatabaseTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("smc_db_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) +
                                        "_" + std::to_string(::getpid()));
    db_ = std::make_unique<TinyDb>(dir_ / "db");
  }
  void TearDown() override { fs::remove_all(dir_); }

  // The DatabaseError message of opening the database as it is on disk.
  std::string refusal(bool verify = false) {
    try {
      Database::open((dir_ / "db").string(), verify);
    } catch (const DatabaseError& e) {
      return e.what();
    } catch (const std::exception& e) {
      return std::string("(not a DatabaseError) ") + e.what();
    }
    return "(opened)";
  }
  std::string file(const std::string& name) const { return (dir_ / "db" / name).string(); }

  fs::path dir_;
  std::unique_ptr<TinyDb> db_;
};

#define EXPECT_REFUSED(msg, ...)                                                           \
  do {                                                                                     \
    const std::string _m = (msg);                                                          \
    for (const std::string& _part : std::vector<std::string>{__VA_ARGS__}) {                                    \
      EXPECT_NE(_m.find(_part), std::string::npos) << "missing '" << _part << "' in: " << _m; \
    }                                                                                      \
  } while (0)

TEST_F(DatabaseTest, OpensAndReadsEverything) {
  const std::string path = db_->write();
  const Database db = Database::open(path, true);
  EXPECT_EQ(db.n_frames(), 5u);
  EXPECT_DOUBLE_EQ(db.fps(), 30.0);
  EXPECT_EQ(db.schema_version(), 1);
  EXPECT_EQ(db.package_version(), "0.1.0");
  EXPECT_EQ(db.created(), "2026-12-13T04:00:00Z");
  EXPECT_EQ(db.sensor_step(), 2);
  EXPECT_DOUBLE_EQ(db.gravity()[1], -9.81);
  EXPECT_EQ(db.skeleton_name(), "tiny");
  EXPECT_EQ(db.n_nodes(), 3u);
  EXPECT_EQ(db.node_names(), (std::vector<std::string>{"root", "spine", "head"}));
  EXPECT_EQ(db.node_parents(), (std::vector<int>{-1, 0, 1}));
  EXPECT_DOUBLE_EQ(db.node_offsets()[2][1], 0.2);
  EXPECT_EQ(db.rotation_orders()[0], "XYZ");
  EXPECT_EQ(db.node_is_end(), (std::vector<bool>{false, false, true}));
  EXPECT_EQ(db.n_sites(), 7u);
  EXPECT_EQ(db.site_names(), kSites);
  EXPECT_EQ(db.sites()[3].joint, "spine");
  EXPECT_DOUBLE_EQ(db.sites()[3].offset[1], 3.0);
  EXPECT_DOUBLE_EQ(db.sites()[3].mount[3], 1.0);
  EXPECT_EQ(db.site_index("head"), 4u);
  ASSERT_EQ(db.clips().size(), 2u);
  EXPECT_EQ(db.clips()[1].name, "jump");
  EXPECT_EQ(db.clips()[1].performer, "mm");
  EXPECT_EQ(db.clips()[1].motion_class, "jump");
  EXPECT_EQ(db.clips()[1].source, "b/jump.bvh");
  EXPECT_DOUBLE_EQ(db.clips()[1].source_fps, 60.0);
  EXPECT_EQ(db.clips()[1].start, 3);
  EXPECT_EQ(db.clips()[1].length, 2);
  EXPECT_EQ(db.clip_of(2), 0u);
  EXPECT_EQ(db.clip_of(3), 1u);
  EXPECT_THROW(db.clip_of(5), sparsemocap::InvalidArgument);

  // Arrays: value i of each array is base + 0.5 i.
  EXPECT_EQ(db.accelerations()[0], 0.0f);
  EXPECT_EQ(db.accelerations()[104], 52.0f);
  EXPECT_EQ(db.free_accelerations()[1], 1000.5f);
  EXPECT_EQ(db.site_positions()[2], 2001.0f);
  EXPECT_EQ(db.site_orientations()[139], 3069.5f);
  EXPECT_EQ(db.root_velocity()[14], 4007.0f);
  EXPECT_EQ(db.root_height()[4], 5002.0f);
  EXPECT_EQ(db.root_yaw_rate()[1], 6000.5f);
  EXPECT_EQ(db.rotations()[59], 7029.5f);
  EXPECT_EQ(db.joint_positions()[44], 8022.0f);
  EXPECT_EQ(db.clip_index()[3], 1);
  EXPECT_EQ(db.frame_index()[4], 1);

  const auto view = db.array("site_orientations");
  EXPECT_EQ(view.shape, (std::vector<std::int64_t>{5, 7, 4}));
  EXPECT_EQ(view.size(), 140u);
  EXPECT_EQ(view.dtype, sparsemocap::DType::kFloat32);
  EXPECT_EQ(view.data, static_cast<const void*>(db.site_orientations()));
  EXPECT_EQ(db.array("clip_index").dtype, sparsemocap::DType::kInt32);
  EXPECT_THROW(db.array("nope"), sparsemocap::InvalidArgument);
  EXPECT_EQ(Database::array_names().size(), 11u);
  EXPECT_NE(db.manifest_json().find("sparsemocap-database"), std::string::npos);
}

TEST_F(DatabaseTest, GivesTheViewsTheGraphAndSolverNeed) {
  const Database db = Database::open(db_->write());
  const sparsemocap::KinematicsView v = db.kinematics_view();
  EXPECT_EQ(v.n_frames, 5u);
  EXPECT_EQ(v.n_sites, 7u);
  EXPECT_EQ(v.clip_index, db.clip_index());
  EXPECT_EQ(v.site_positions, db.site_positions());
  EXPECT_EQ(v.site_orientations, db.site_orientations());
  EXPECT_EQ(v.root_velocity, db.root_velocity());
  EXPECT_EQ(v.root_height, db.root_height());
  EXPECT_EQ(v.root_yaw_rate, db.root_yaw_rate());
  EXPECT_FLOAT_EQ(v.fps, 30.0f);
  EXPECT_TRUE(v.has_sensor_kinematics());
  const sparsemocap::SkeletonKinematics all = db.skeleton_kinematics();
  EXPECT_EQ(all.n_nodes(), 3u);
  EXPECT_EQ(all.n_sites(), 7u);
  const sparsemocap::SkeletonKinematics two = db.skeleton_kinematics({"head", "lwrist"});
  ASSERT_EQ(two.n_sites(), 2u);
  EXPECT_EQ(two.sites()[0].joint, db.node_index(db.sites()[db.site_index("head")].joint));
  EXPECT_DOUBLE_EQ(two.offset(2).y, 0.2);
  EXPECT_THROW(db.skeleton_kinematics({"nose"}), sparsemocap::InvalidArgument);
  EXPECT_THROW(db.node_index("tail"), sparsemocap::InvalidArgument);
}

TEST_F(DatabaseTest, FeaturesPickSitesInOrder) {
  const Database db = Database::open(db_->write());
  const auto f = db.features({"head", "lwrist"});
  ASSERT_EQ(f.size(), 5u * 6u);
  for (std::size_t r = 0; r < 5; ++r) {
    for (std::size_t c = 0; c < 3; ++c) {
      EXPECT_EQ(f[r * 6 + c], db.accelerations()[(r * 7 + 4) * 3 + c]);
      EXPECT_EQ(f[r * 6 + 3 + c], db.accelerations()[(r * 7 + 0) * 3 + c]);
    }
  }
  EXPECT_THROW(db.features({}), sparsemocap::InvalidArgument);
  EXPECT_THROW(db.features({"head", "head"}), sparsemocap::InvalidArgument);
  try {
    db.features({"knee"});
    FAIL();
  } catch (const sparsemocap::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("unknown sensor site \"knee\""), std::string::npos);
  }
}

TEST_F(DatabaseTest, CopiesShareTheMappingAndOutliveTheOriginal) {
  const std::string path = db_->write();
  const float* acc = nullptr;
  Database copy = [&] {
    Database db = Database::open(path);
    acc = db.accelerations();
    return db;
  }();
  EXPECT_EQ(copy.accelerations(), acc);
  EXPECT_EQ(copy.accelerations()[2], 1.0f);
}

TEST_F(DatabaseTest, RefusesMissingDirectoryAndManifest) {
  EXPECT_REFUSED(refusal(), (dir_ / "db").string() + ": not a database directory", "does not exist");
  db_->write();
  fs::remove(file("manifest.json"));
  EXPECT_REFUSED(refusal(), file("manifest.json") + ": missing", "not a sparsemocap database");
}

TEST_F(DatabaseTest, RefusesBadManifest) {
  db_->write([](std::string& m) { replace_once(m, "\"fps\": 30.0,", "\"fps\": 30.0,,"); });
  EXPECT_REFUSED(refusal(), file("manifest.json") + ":6:", "unreadable manifest");

  db_->write([](std::string& m) { replace_once(m, "sparsemocap-database", "something-else"); });
  EXPECT_REFUSED(refusal(), file("manifest.json") + ": not a sparsemocap database manifest", "\"something-else\"");

  db_->write([](std::string& m) { replace_once(m, "\"schema_version\": 1", "\"schema_version\": 2"); });
  EXPECT_REFUSED(refusal(), file("manifest.json"), "unsupported schema version 2");

  db_->write([](std::string& m) { replace_once(m, "\"schema_version\": 1", "\"schema_version\": \"1\""); });
  EXPECT_REFUSED(refusal(), "unsupported schema version string");

  db_->write([](std::string& m) { replace_once(m, " \"fps\": 30.0,\n", ""); });
  EXPECT_REFUSED(refusal(), file("manifest.json"), "field \"fps\" missing");

  db_->write([](std::string& m) { replace_once(m, "\"fps\": 30.0", "\"fps\": -1"); });
  EXPECT_REFUSED(refusal(), "fps: must be a positive number");

  db_->write([](std::string& m) { replace_once(m, "\"n_frames\": 5", "\"n_frames\": 5.0"); });
  EXPECT_REFUSED(refusal(), "n_frames: expected an integer");

  db_->write([](std::string& m) { replace_once(m, "\"parents\": [-1, 0, 1]", "\"parents\": [-1, 2, 1]"); });
  EXPECT_REFUSED(refusal(), "cycle");

  db_->write([](std::string& m) { replace_once(m, "\"is_end\": [false, false, true]", "\"is_end\": [false, true]"); });
  EXPECT_REFUSED(refusal(), "skeleton.is_end: expected 3 elements");

  db_->write([](std::string& m) { replace_once(m, "\"name\": \"rwrist\"", "\"name\": \"lwrist\""); });
  EXPECT_REFUSED(refusal(), "site \"lwrist\" appears twice");

  db_->write([](std::string& m) { replace_once(m, "\"mount\": [0, 0, 0, 1]", "\"mount\": [0, 0, 1]"); });
  EXPECT_REFUSED(refusal(), "sites[0].mount: expected 4 elements");
}

TEST_F(DatabaseTest, RefusesInconsistentClipTable) {
  db_->write([](std::string& m) { replace_once(m, "\"start\": 3", "\"start\": 4"); });
  EXPECT_REFUSED(refusal(), "clips[1].start", "starts at row 4, expected 3");

  db_->write([](std::string& m) { replace_once(m, "\"length\": 2", "\"length\": 1"); });
  EXPECT_REFUSED(refusal(), "the clips cover 4 rows, n_frames is 5");

  db_->arrays["clip_index"].data = bytes_of(std::vector<std::int32_t>{0, 0, 1, 1, 1});
  db_->write();
  EXPECT_REFUSED(refusal(), file("clip_index.npy") + ": row 2 holds clip 1");

  db_->arrays["clip_index"].data = bytes_of(std::vector<std::int32_t>{0, 0, 0, 1, 1});
  db_->arrays["frame_index"].data = bytes_of(std::vector<std::int32_t>{0, 1, 3, 0, 1});
  db_->write();
  EXPECT_REFUSED(refusal(), file("frame_index.npy") + ": row 2 holds frame 3", "contiguous and in time order");
}

TEST_F(DatabaseTest, RefusesMissingOrUnlistedArray) {
  db_->write();
  fs::remove(file("rotations.npy"));
  EXPECT_REFUSED(refusal(), file("rotations.npy") + ": cannot open");

  db_->write([](std::string& m) {
    const auto at = m.find("  \"root_height\"");
    const auto end = m.find("\n", at);
    m.erase(at, end - at + 1);
  });
  EXPECT_REFUSED(refusal(), file("manifest.json"), "array \"root_height\" is not listed");

  db_->write([](std::string& m) { replace_once(m, "\"file\": \"rotations.npy\"", "\"file\": \"../rotations.npy\""); });
  EXPECT_REFUSED(refusal(), "arrays.rotations.file", "not a plain file name");
}

TEST_F(DatabaseTest, RefusesManifestShapeOrDtypeOtherThanTheFormat) {
  // Both the manifest and the file say [5, 7, 2]: the format says [N, S, 3].
  db_->arrays["site_positions"].shape = {5, 7, 2};
  db_->arrays["site_positions"].data.resize(5 * 7 * 2 * 4);
  db_->write();
  EXPECT_REFUSED(refusal(), "arrays.site_positions: listed as <f4 (5, 7, 2), expected <f4 (5, 7, 3)");

  db_->arrays["site_positions"] = db_->arrays["free_accelerations"];
  db_->arrays["clip_index"].descr = "<f4";
  db_->write();
  EXPECT_REFUSED(refusal(), "arrays.clip_index: listed as <f4 (5,), expected <i4 (5,)");
}

TEST_F(DatabaseTest, RefusesHeaderThatDisagreesWithTheManifest) {
  db_->write();
  // The file holds [5, 21] instead of [5, 7, 3] (same size).
  TestArray other = db_->arrays["accelerations"];
  other.shape = {5, 21};
  auto bytes = npy_file(other);
  std::ofstream(file("accelerations.npy"), std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  EXPECT_REFUSED(refusal(), file("accelerations.npy") + ": header says <f4 (5, 21), manifest says <f4 (5, 7, 3)");

  db_->write();
  other = db_->arrays["root_height"];
  other.descr = "<i4";
  bytes = npy_file(other);
  std::ofstream(file("root_height.npy"), std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  EXPECT_REFUSED(refusal(), file("root_height.npy") + ": header says <i4 (5,)");

  db_->fortran["rotations"] = true;
  db_->write();
  EXPECT_REFUSED(refusal(), file("rotations.npy") + ": stored in Fortran order");
}

TEST_F(DatabaseTest, RefusesTruncatedOrDamagedNpy) {
  db_->write();
  fs::resize_file(file("joint_positions.npy"), fs::file_size(file("joint_positions.npy")) - 4);
  EXPECT_REFUSED(refusal(), file("joint_positions.npy") + ": truncated", "(5, 3, 3) needs");

  db_->write();
  fs::resize_file(file("joint_positions.npy"), 30);  // cut inside the header
  EXPECT_REFUSED(refusal(), file("joint_positions.npy") + ": truncated .npy header");

  db_->write();
  std::ofstream(file("root_yaw_rate.npy"), std::ios::binary) << "not an npy file at all";
  EXPECT_REFUSED(refusal(), file("root_yaw_rate.npy") + ": not a .npy file");
}

TEST_F(DatabaseTest, ChecksumsAreVerifiedOnlyWhenAsked) {
  db_->write();
  EXPECT_EQ(refusal(true), "(opened)");
  // Change one data byte of root_velocity (the rows stay consistent).
  {
    const auto size = static_cast<std::streamoff>(fs::file_size(file("root_velocity.npy")));
    std::fstream f(file("root_velocity.npy"), std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(size - 3);
    f.put('\x7f');
  }
  EXPECT_EQ(refusal(false), "(opened)");
  EXPECT_REFUSED(refusal(true), file("root_velocity.npy") + ": SHA-256 mismatch", "altered or damaged");

  db_->write([](std::string& m) {
    const auto at = m.find("\"sha256\": \"");
    m.replace(at, 11 + 64 + 1, "\"sha256\": 5");
  });
  EXPECT_REFUSED(refusal(true), "arrays.accelerations.sha256: expected a string");
}

TEST_F(DatabaseTest, SensorStepMayBeNull) {
  db_->write([](std::string& m) { replace_once(m, "\"sensor_step\": 2", "\"sensor_step\": null"); });
  EXPECT_EQ(Database::open((dir_ / "db").string()).sensor_step(), 0);
}

}  // namespace
