// .npy headers, memory-mapped files and SHA-256 (cpp/include/sparsemocap/npy.hpp).
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "sparsemocap/errors.hpp"
#include "sparsemocap/npy.hpp"

#if defined(__unix__) || defined(__APPLE__)
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>
#define SMC_TEST_POSIX 1
#endif

namespace {

using sparsemocap::FormatError;
using sparsemocap::NpyArray;
using sparsemocap::NpyHeader;
using sparsemocap::parse_npy_header;
using sparsemocap::Sha256;
using sparsemocap::sha256_hex;

// --------------------------------------------------------------- SHA-256
// Test vectors of FIPS 180-4 / NIST's examples.

TEST(Sha256, KnownVectors) {
  EXPECT_EQ(sha256_hex("", 0), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(sha256_hex("abc", 3), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  const std::string two_blocks = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
  EXPECT_EQ(sha256_hex(two_blocks.data(), two_blocks.size()),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  const std::string long_msg =
      "abcdefghbcdefghicdefghijdefghijkefghijklfghijklmghijklmnhijklmnoijklmnopjklmnopqklmnopqrlmnopqrsmnopqrstnopqrstu";
  EXPECT_EQ(sha256_hex(long_msg.data(), long_msg.size()),
            "cf5b16a778af8380036ce59e7b0492370b249b11e8f07a51afac45037afee9d1");
  const std::string million(1000000, 'a');
  EXPECT_EQ(sha256_hex(million.data(), million.size()),
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

TEST(Sha256, IncrementalEqualsOneShot) {
  std::string msg;
  for (int i = 0; i < 1000; ++i) msg += static_cast<char>(i * 7 + 3);
  const std::string whole = sha256_hex(msg.data(), msg.size());
  for (std::size_t split : {0u, 1u, 55u, 56u, 63u, 64u, 65u, 127u, 500u, 1000u}) {
    Sha256 h;
    h.update(msg.data(), split);
    for (std::size_t i = split; i < msg.size(); i += 13) h.update(msg.data() + i, std::min<std::size_t>(13, msg.size() - i));
    EXPECT_EQ(Sha256::hex(h.finish()), whole) << "split " << split;
  }
  // Lengths around the padding boundary.
  for (std::size_t n : {55u, 56u, 57u, 63u, 64u, 119u, 120u}) {
    const std::string a(n, 'x');
    Sha256 h;
    for (char c : a) h.update(&c, 1);
    EXPECT_EQ(Sha256::hex(h.finish()), sha256_hex(a.data(), a.size())) << n;
  }
}

TEST(Sha256, HardwareEqualsPortable) {
  // The SHA-extension compression (when this CPU has it) against the
  // portable one, on pseudo-random data of 0..40 blocks from several states.
  if (!sparsemocap::detail::sha256_hardware_available()) GTEST_SKIP() << "no SHA extensions on this CPU";
  std::vector<std::uint8_t> data(64 * 40);
  std::uint32_t x = 12345;
  for (auto& byte : data) {
    x = x * 1664525u + 1013904223u;
    byte = static_cast<std::uint8_t>(x >> 24);
  }
  for (std::size_t n : {1u, 2u, 3u, 7u, 16u, 40u}) {
    std::uint32_t a[8], b[8];
    for (int i = 0; i < 8; ++i) a[i] = b[i] = 0x01234567u * static_cast<std::uint32_t>(i + n) + 0x9e3779b9u;
    sparsemocap::detail::sha256_blocks_portable(a, data.data(), n);
    ASSERT_TRUE(sparsemocap::detail::sha256_blocks_hardware(b, data.data(), n));
    for (int i = 0; i < 8; ++i) EXPECT_EQ(a[i], b[i]) << "blocks " << n << " word " << i;
  }
}

// --------------------------------------------------------------- headers

// Bytes of a .npy header as NumPy writes it (padded to 64 bytes, '\n').
std::vector<std::uint8_t> npy_bytes(const std::string& dict, int major = 1, std::size_t align = 64) {
  const std::size_t len_bytes = major == 1 ? 2 : 4;
  std::string header = dict;
  const std::size_t pre = 8 + len_bytes;
  while ((pre + header.size() + 1) % align != 0) header += ' ';
  header += '\n';
  std::vector<std::uint8_t> out = {0x93, 'N', 'U', 'M', 'P', 'Y', static_cast<std::uint8_t>(major), 0};
  for (std::size_t i = 0; i < len_bytes; ++i) out.push_back(static_cast<std::uint8_t>(header.size() >> (8 * i)));
  out.insert(out.end(), header.begin(), header.end());
  return out;
}

NpyHeader parse(const std::vector<std::uint8_t>& b) { return parse_npy_header(b.data(), b.size(), "a.npy"); }

std::string error_of(const std::vector<std::uint8_t>& b) {
  try {
    parse(b);
  } catch (const FormatError& e) {
    return e.what();
  }
  return "(accepted)";
}

TEST(NpyHeader, ParsesNumpyHeaders) {
  NpyHeader h = parse(npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (11000, 7, 3), }"));
  EXPECT_EQ(h.major_version, 1);
  EXPECT_EQ(h.descr, "<f4");
  EXPECT_FALSE(h.fortran_order);
  EXPECT_EQ(h.shape, (std::vector<std::int64_t>{11000, 7, 3}));
  EXPECT_EQ(h.data_offset % 64, 0u);
  EXPECT_EQ(h.item_size, 4u);
  EXPECT_EQ(h.count(), 11000u * 21u);

  h = parse(npy_bytes("{'descr': '<i4', 'fortran_order': True, 'shape': (5,), }", 2));
  EXPECT_EQ(h.major_version, 2);
  EXPECT_TRUE(h.fortran_order);
  EXPECT_EQ(h.shape, (std::vector<std::int64_t>{5}));
  EXPECT_EQ(h.data_offset % 64, 0u);

  h = parse(npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (), }", 1, 16));
  EXPECT_TRUE(h.shape.empty());
  EXPECT_EQ(h.count(), 1u);
  EXPECT_EQ(h.item_size, 8u);
  EXPECT_EQ(h.data_offset % 16, 0u);

  // Key order and spacing are free; double quotes are accepted.
  h = parse(npy_bytes("{\"shape\":(2,3),\"fortran_order\":False,\"descr\":\"|u1\"}"));
  EXPECT_EQ(h.shape, (std::vector<std::int64_t>{2, 3}));
  EXPECT_EQ(h.item_size, 1u);

  EXPECT_EQ(sparsemocap::format_shape({}), "()");
  EXPECT_EQ(sparsemocap::format_shape({5}), "(5,)");
  EXPECT_EQ(sparsemocap::format_shape({2, 3}), "(2, 3)");
}

TEST(NpyHeader, RefusesMalformedHeaders) {
  const std::string good = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }";
  auto bad_magic = npy_bytes(good);
  bad_magic[1] = 'X';
  EXPECT_NE(error_of(bad_magic).find("not a .npy file"), std::string::npos);
  auto bad_version = npy_bytes(good);
  bad_version[6] = 4;
  EXPECT_NE(error_of(bad_version).find("unsupported .npy format version 4.0"), std::string::npos);
  auto cut = npy_bytes(good);
  cut.resize(40);
  EXPECT_NE(error_of(cut).find("truncated .npy header"), std::string::npos);
  EXPECT_NE(error_of({0x93, 'N', 'U'}).find("not a .npy file"), std::string::npos);

  struct Bad {
    const char* dict;
    const char* reason;
  };
  const Bad cases[] = {
      {"{'descr': '<f4', 'shape': (2, 3), }", "lacks one of"},
      {"{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), 'x': 1}", "unexpected key 'x'"},
      {"{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (2,), }", "structured dtypes"},
      {"{'descr': '<f4', 'fortran_order': False, 'shape': (2), }", "trailing comma"},
      {"{'descr': '<f4', 'fortran_order': False, 'shape': (-2,), }", "non-negative integer"},
      {"{'descr': '<f4', 'fortran_order': false, 'shape': (2,), }", "True or False"},
      {"{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': (2,), }", "duplicate key"},
      {"{'descr': 'f4', 'fortran_order': False, 'shape': (2,), }", "unsupported dtype"},
      {"{'descr': '<U8', 'fortran_order': False, 'shape': (2,), }", "unsupported dtype"},
      {"{'descr': '<f3', 'fortran_order': False, 'shape': (2,), }", "unsupported dtype"},
      {"{'descr': '<f4', 'fortran_order': False, 'shape': (2,), } x", "followed only by spaces"},
      {"{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999, 99999999999, 9999999999), }",
       "too large"},
  };
  for (const auto& c : cases) {
    const std::string err = error_of(npy_bytes(c.dict));
    EXPECT_NE(err.find(c.reason), std::string::npos) << c.dict << "\n" << err;
    EXPECT_EQ(err.rfind("a.npy: ", 0), 0u) << err;
  }
}

// --------------------------------------------------------------- files

class NpyFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("smc_npy_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::string write(const std::string& name, const std::vector<std::uint8_t>& bytes) {
    const auto p = (dir_ / name).string();
    std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()),
                                              static_cast<std::streamsize>(bytes.size()));
    return p;
  }
  std::filesystem::path dir_;
};

TEST_F(NpyFiles, OpensAndMapsArray) {
  auto bytes = npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }");
  const float values[6] = {1, 2, 3, 4, 5, 6.5f};
  const auto* vb = reinterpret_cast<const std::uint8_t*>(values);
  bytes.insert(bytes.end(), vb, vb + sizeof(values));
  const auto path = write("a.npy", bytes);
  const NpyArray a = NpyArray::open(path);
  EXPECT_EQ(a.header().shape, (std::vector<std::int64_t>{2, 3}));
  const float* d = static_cast<const float*>(a.data());
  EXPECT_EQ(d[5], 6.5f);
  EXPECT_TRUE(a.file()->is_mapped());
  EXPECT_EQ(a.file()->size(), bytes.size());
  EXPECT_EQ(sha256_hex(a.file()->data(), a.file()->size()), sha256_hex(bytes.data(), bytes.size()));
}

TEST_F(NpyFiles, MisalignedDataIsCopied) {
  // A (non-NumPy) header of odd length: data starts at an odd offset.
  std::string dict = "{'descr': '<i4', 'fortran_order': False, 'shape': (3,)}";
  std::string header = dict;
  while ((10 + header.size() + 1) % 4 != 1) header += ' ';
  header += '\n';
  std::vector<std::uint8_t> bytes = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, static_cast<std::uint8_t>(header.size()), 0};
  bytes.insert(bytes.end(), header.begin(), header.end());
  const std::int32_t values[3] = {7, -8, 9};
  const auto* vb = reinterpret_cast<const std::uint8_t*>(values);
  bytes.insert(bytes.end(), vb, vb + sizeof(values));
  const NpyArray a = NpyArray::open(write("odd.npy", bytes));
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(a.data()) % 4, 0u);
  EXPECT_EQ(static_cast<const std::int32_t*>(a.data())[1], -8);
}

TEST_F(NpyFiles, RefusesTruncatedAndOverlongFiles) {
  auto bytes = npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (4,), }");
  const std::size_t full = bytes.size() + 16;
  bytes.resize(full - 1);  // one byte short of 4 floats
  try {
    NpyArray::open(write("short.npy", bytes));
    FAIL() << "accepted a truncated file";
  } catch (const FormatError& e) {
    const std::string want = "short.npy: truncated: file has " + std::to_string(full - 1) + " bytes, its header <f4 (4,) needs " + std::to_string(full);
    EXPECT_NE(std::string(e.what()).find(want), std::string::npos) << e.what();
  }
  bytes.resize(bytes.size() + 2);
  EXPECT_THROW(NpyArray::open(write("long.npy", bytes)), FormatError);
  EXPECT_THROW(NpyArray::open(write("empty.npy", {})), FormatError);
}

TEST_F(NpyFiles, MissingFileIsAnError) {
  try {
    sparsemocap::MappedFile::open((dir_ / "nope.npy").string());
    FAIL();
  } catch (const sparsemocap::Error& e) {
    EXPECT_NE(std::string(e.what()).find("nope.npy: cannot open"), std::string::npos);
  }
  EXPECT_THROW(sparsemocap::MappedFile::open(dir_.string()), sparsemocap::Error);  // a directory
}

#if SMC_TEST_POSIX
// Issue 13, item 4: a FIFO in place of an array hung the reader forever
// (::open of a FIFO without a writer blocks). Every non-regular object must
// be refused at once; the alarm kills the test binary if an open blocks.
class NoBlockingOpen : public NpyFiles {
 protected:
  void SetUp() override {
    NpyFiles::SetUp();
    ::alarm(20);
  }
  void TearDown() override {
    ::alarm(0);
    NpyFiles::TearDown();
  }
  static std::string error_of(const std::string& path) {
    try {
      NpyArray::open(path);
    } catch (const sparsemocap::Error& e) {
      return e.what();
    }
    return "no error";
  }
};

TEST_F(NoBlockingOpen, FifoIsRefusedWithoutBlocking) {
  const auto fifo = (dir_ / "poses.npy").string();
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  EXPECT_EQ(error_of(fifo), fifo + ": is a FIFO (named pipe), not a regular file");
}

TEST_F(NoBlockingOpen, DirectorySocketDeviceAndSymlinkAreRefused) {
  const auto sub = dir_ / "dir.npy";
  std::filesystem::create_directory(sub);
  EXPECT_EQ(error_of(sub.string()), sub.string() + ": is a directory, not a regular file");

  const auto sock_path = (dir_ / "s.npy").string();
  const int sock = ::socket(AF_UNIX, SOCK_STREAM, 0);
  ASSERT_GE(sock, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  ASSERT_LT(sock_path.size(), sizeof(addr.sun_path));
  std::memcpy(addr.sun_path, sock_path.c_str(), sock_path.size() + 1);
  ASSERT_EQ(::bind(sock, reinterpret_cast<const sockaddr*>(&addr), sizeof(addr)), 0);
  // Opening a socket file fails (ENXIO) rather than blocking: one clear error.
  EXPECT_EQ(error_of(sock_path), sock_path + ": is a socket, not a regular file");
  ::close(sock);

  EXPECT_EQ(error_of("/dev/null"), "/dev/null: is a character device, not a regular file");

  auto bytes = npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (0,), }");
  const auto target = write("real.npy", bytes);
  const auto link = (dir_ / "link.npy").string();
  std::filesystem::create_symlink(target, link);
  EXPECT_EQ(error_of(link), link + ": is a symbolic link, not a regular file");
  const auto fifo = (dir_ / "fifo").string();
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const auto fifo_link = (dir_ / "fifo_link.npy").string();
  std::filesystem::create_symlink(fifo, fifo_link);
  EXPECT_EQ(error_of(fifo_link), fifo_link + ": is a symbolic link, not a regular file");
  EXPECT_NO_THROW(NpyArray::open(target));
}
#endif

}  // namespace
