// libFuzzer target: Database::open on a whole database directory.
//
// An input is a little container of files: records of
//   [1 byte: which file][4 bytes little-endian: length][length bytes]
// where file 0 is manifest.json and file k >= 1 is the k-th array of
// Database::array_names() as "<name>.npy" (names are never taken from the
// input, so nothing is written outside the scratch directory). A last byte
// that does not start a full record selects checksum verification (odd).
// The files are written to a scratch directory and opened; only
// DatabaseError may escape, and an opened database must be readable through
// its accessors. tests/fuzz/make_seeds.py writes seeds in this format.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "sparsemocap/database.hpp"
#include "sparsemocap/errors.hpp"

namespace fs = std::filesystem;

namespace {

const fs::path& scratch() {
  static const fs::path dir = [] {
    // Memory-backed when there is /dev/shm (every input writes ~12 files), unless TMPDIR says otherwise.
    std::error_code ec;
    const fs::path base =
        std::getenv("TMPDIR") == nullptr && fs::is_directory("/dev/shm", ec) ? fs::path("/dev/shm") : fs::temp_directory_path();
    std::string tmpl = (base / "smc_fuzz_db_XXXXXX").string();
    if (::mkdtemp(tmpl.data()) == nullptr) std::abort();
    std::atexit([] { std::error_code ec; fs::remove_all(scratch(), ec); });
    return fs::path(tmpl);
  }();
  return dir;
}

std::string file_name(std::uint8_t which) {
  const auto& names = sparsemocap::Database::array_names();
  const std::size_t k = which % (names.size() + 1);
  return k == 0 ? std::string("manifest.json") : names[k - 1] + ".npy";
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const fs::path& dir = scratch();
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) fs::remove(entry.path(), ec);
  std::size_t pos = 0;
  bool verify = false;
  while (pos < size) {
    if (size - pos < 5) {
      verify = (data[pos] & 1) != 0;
      break;
    }
    const std::uint8_t which = data[pos];
    std::size_t len = 0;
    for (int i = 0; i < 4; ++i) len |= static_cast<std::size_t>(data[pos + 1 + i]) << (8 * i);
    pos += 5;
    if (len > size - pos) len = size - pos;
    std::ofstream out(dir / file_name(which), std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data + pos), static_cast<std::streamsize>(len));
    pos += len;
  }
  try {
    const sparsemocap::Database db = sparsemocap::Database::open(dir.string(), verify);
    // An opened database is consistent: its accessors work on every clip.
    volatile std::size_t sink = db.n_frames() + db.site_names().size();
    for (const auto& name : db.site_names()) sink = sink + db.site_index(name);
    if (!db.site_names().empty()) sink = sink + db.features(db.site_names()).size();
    (void)sink;
  } catch (const sparsemocap::DatabaseError&) {
    // the documented refusal
  }
  return 0;
}
