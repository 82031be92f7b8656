// Files on disk: read-only memory-mapped files, NumPy .npy arrays and
// SHA-256 checksums (what the motion database is made of).
//
// The .npy layout (NumPy's "format.rst", versions 1.0, 2.0 and 3.0): the magic
// bytes "\x93NUMPY", a major and a minor version byte, the header length as
// little-endian uint16 (1.0) or uint32 (2.0, 3.0), then the header: a Python
// dict literal {'descr': <dtype str>, 'fortran_order': <bool>, 'shape': <tuple
// of ints>} padded with spaces and ended by '\n'. The raw array data follows.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace sparsemocap {

/// A whole file, read-only: memory-mapped (POSIX mmap, MAP_PRIVATE,
/// PROT_READ) where available, otherwise read into memory. Throws
/// sparsemocap::Error "path: reason" when the file cannot be opened or mapped.
class MappedFile {
 public:
  static std::shared_ptr<const MappedFile> open(const std::string& path);
  ~MappedFile();
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;

  const std::uint8_t* data() const noexcept { return data_; }
  std::size_t size() const noexcept { return size_; }
  const std::string& path() const noexcept { return path_; }
  /// True when the bytes are a memory mapping (not a copy).
  bool is_mapped() const noexcept { return mapped_; }

 private:
  MappedFile() = default;
  std::string path_;
  const std::uint8_t* data_ = nullptr;
  std::size_t size_ = 0;
  bool mapped_ = false;
  std::vector<std::uint8_t> copy_;  // when not mapped
};

/// The parsed header of a .npy file.
struct NpyHeader {
  int major_version = 0;
  int minor_version = 0;
  std::string descr;  ///< dtype string as written, e.g. "<f4"
  bool fortran_order = false;
  std::vector<std::int64_t> shape;
  std::size_t data_offset = 0;  ///< bytes before the array data
  std::size_t item_size = 0;    ///< bytes per element, from descr

  /// Number of elements (product of shape; 1 for shape ()).
  std::size_t count() const;
  /// Bytes of array data the header announces.
  std::size_t data_bytes() const { return count() * item_size; }
};

/// Parse the header at the start of `bytes` (`size` bytes available).
/// `source` names the file in messages. Throws FormatError "source: reason"
/// for a bad magic string, an unknown version, a header that runs past the
/// end, or a malformed or unsupported dict (structured dtypes, unknown keys).
NpyHeader parse_npy_header(const std::uint8_t* bytes, std::size_t size, const std::string& source);

/// "(11000, 7, 3)", "(5,)", "()": a shape as NumPy prints it.
std::string format_shape(const std::vector<std::int64_t>& shape);

/// A .npy file opened read-only: its header and a pointer to its data, which
/// lives as long as any copy of the NpyArray (it shares the mapping).
class NpyArray {
 public:
  /// Open and check a .npy file: the header must parse and the file size
  /// must equal data_offset + data_bytes exactly (FormatError "path: ..."
  /// naming both sizes otherwise). Data that is not aligned to its item size
  /// in the file is copied into aligned memory.
  static NpyArray open(const std::string& path);

  const NpyHeader& header() const noexcept { return header_; }
  const void* data() const noexcept { return data_; }
  const std::shared_ptr<const MappedFile>& file() const noexcept { return file_; }

 private:
  NpyHeader header_;
  std::shared_ptr<const MappedFile> file_;
  std::shared_ptr<const void> aligned_copy_;
  const void* data_ = nullptr;
};

/// SHA-256 (FIPS 180-4), incremental. On x86-64 CPUs with the SHA
/// extensions (checked with CPUID at run time) the compression uses them
/// (about 20x the portable code); elsewhere portable C++.
class Sha256 {
 public:
  /// allow_hardware = false: always the portable code (for comparisons).
  explicit Sha256(bool allow_hardware = true);
  void update(const void* data, std::size_t n);
  /// The digest; the object must not be updated afterwards.
  std::array<std::uint8_t, 32> finish();
  /// Lower-case hexadecimal of a digest (64 characters).
  static std::string hex(const std::array<std::uint8_t, 32>& digest);

 private:
  void blocks(const std::uint8_t* p, std::size_t n);
  std::array<std::uint32_t, 8> h_;
  std::array<std::uint8_t, 64> buf_{};
  std::size_t buf_len_ = 0;
  std::uint64_t total_ = 0;
  bool allow_hardware_ = true;
};

/// Lower-case hex SHA-256 of a byte range.
std::string sha256_hex(const void* data, std::size_t n);

namespace detail {
/// The SHA-256 compression of n 64-byte blocks into state[8]: portable C++.
void sha256_blocks_portable(std::uint32_t* state, const std::uint8_t* p, std::size_t n);
/// The same with the x86 SHA extensions; returns false (and does nothing)
/// when the CPU or the build lacks them. Exposed for the tests.
bool sha256_blocks_hardware(std::uint32_t* state, const std::uint8_t* p, std::size_t n);
bool sha256_hardware_available();
}  // namespace detail

}  // namespace sparsemocap
