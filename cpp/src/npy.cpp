#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && !defined(SPARSEMOCAP_NO_SHA_NI)
#define SMC_SHA_NI 1
#include <cpuid.h>
#include <immintrin.h>
#else
#define SMC_SHA_NI 0
#endif
#include "sparsemocap/npy.hpp"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <string_view>

#include "sparsemocap/errors.hpp"

#if defined(__unix__) || defined(__APPLE__)
#define SPARSEMOCAP_HAVE_MMAP 1
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#else
#define SPARSEMOCAP_HAVE_MMAP 0
#endif

namespace sparsemocap {

// ---------------------------------------------------------------- MappedFile

#if SPARSEMOCAP_HAVE_MMAP
namespace {

/// "is a directory", "is a FIFO (named pipe)", ... for an error message.
std::string file_type_name(mode_t mode) {
  if (S_ISDIR(mode)) return "is a directory";
  if (S_ISFIFO(mode)) return "is a FIFO (named pipe)";
  if (S_ISSOCK(mode)) return "is a socket";
  if (S_ISCHR(mode)) return "is a character device";
  if (S_ISBLK(mode)) return "is a block device";
  if (S_ISLNK(mode)) return "is a symbolic link";
  return "is not a plain file";
}

}  // namespace
#endif

MappedFile::~MappedFile() {
#if SPARSEMOCAP_HAVE_MMAP
  if (mapped_ && data_ != nullptr) {
    ::munmap(const_cast<std::uint8_t*>(data_), size_);
  }
#endif
}

std::shared_ptr<const MappedFile> MappedFile::open(const std::string& path) {
  std::shared_ptr<MappedFile> f(new MappedFile());
  f->path_ = path;
#if SPARSEMOCAP_HAVE_MMAP
  // A FIFO, socket or device in place of an array must not block the open
  // (a FIFO without a writer waits forever): O_NONBLOCK makes every open
  // return at once, O_NOFOLLOW refuses a symbolic link as the last component,
  // and the type is checked on the opened descriptor (no race with lstat).
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK | O_NOFOLLOW | O_NOCTTY);
  if (fd < 0) {
    const int err = errno;
    struct stat lst {};
    // ELOOP (a symlink), ENXIO (a socket), ...: say what the object is.
    if (::lstat(path.c_str(), &lst) == 0 && !S_ISREG(lst.st_mode)) {
      throw Error(path + ": " + file_type_name(lst.st_mode) + ", not a regular file");
    }
    throw Error(path + ": cannot open: " + std::strerror(err));
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    const int err = errno;
    ::close(fd);
    throw Error(path + ": cannot stat: " + std::strerror(err));
  }
  if (!S_ISREG(st.st_mode)) {
    ::close(fd);
    throw Error(path + ": " + file_type_name(st.st_mode) + ", not a regular file");
  }
  f->size_ = static_cast<std::size_t>(st.st_size);
  if (f->size_ > 0) {
    void* p = ::mmap(nullptr, f->size_, PROT_READ, MAP_PRIVATE, fd, 0);
    if (p == MAP_FAILED) {
      const int err = errno;
      ::close(fd);
      throw Error(path + ": cannot memory-map: " + std::strerror(err));
    }
    f->data_ = static_cast<const std::uint8_t*>(p);
    f->mapped_ = true;
  }
  ::close(fd);  // the mapping stays valid
#else
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open");
  in.seekg(0, std::ios::end);
  const auto end = in.tellg();
  if (end < 0) throw Error(path + ": cannot determine the file size");
  in.seekg(0, std::ios::beg);
  f->copy_.resize(static_cast<std::size_t>(end));
  if (!f->copy_.empty() && !in.read(reinterpret_cast<char*>(f->copy_.data()), static_cast<std::streamsize>(end))) {
    throw Error(path + ": read error");
  }
  f->data_ = f->copy_.data();
  f->size_ = f->copy_.size();
#endif
  return f;
}

// ---------------------------------------------------------------- .npy header

std::size_t NpyHeader::count() const {
  std::size_t n = 1;
  for (auto d : shape) n *= static_cast<std::size_t>(d);
  return n;
}

std::string format_shape(const std::vector<std::int64_t>& shape) {
  std::string s = "(";
  for (std::size_t i = 0; i < shape.size(); ++i) {
    if (i) s += ", ";
    s += std::to_string(shape[i]);
  }
  if (shape.size() == 1) s += ",";
  return s + ")";
}

namespace {

// Parser of the header dict, a small subset of Python literal syntax.
class HeaderParser {
 public:
  HeaderParser(std::string_view text, const std::string& source) : s_(text), source_(source) {}

  void parse(NpyHeader& h) {
    ws();
    expect('{');
    bool have_descr = false, have_fortran = false, have_shape = false;
    for (;;) {
      ws();
      if (peek() == '}') break;
      const std::string key = str();
      ws();
      expect(':');
      ws();
      if (key == "descr") {
        if (have_descr) fail("duplicate key 'descr'");
        if (peek() == '[') fail("structured dtypes (a list in 'descr') are not supported");
        h.descr = str();
        have_descr = true;
      } else if (key == "fortran_order") {
        if (have_fortran) fail("duplicate key 'fortran_order'");
        h.fortran_order = boolean();
        have_fortran = true;
      } else if (key == "shape") {
        if (have_shape) fail("duplicate key 'shape'");
        h.shape = tuple();
        have_shape = true;
      } else {
        fail("unexpected key '" + key + "' in the header");
      }
      ws();
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      if (peek() == '}') break;
      fail("expected ',' or '}' in the header dict");
    }
    ++pos_;  // '}'
    while (pos_ < s_.size() && s_[pos_] == ' ') ++pos_;
    if (pos_ + 1 != s_.size() || s_[pos_] != '\n') {
      fail("the header dict must be followed only by spaces and a final newline");
    }
    if (!have_descr || !have_fortran || !have_shape) {
      fail("the header lacks one of 'descr', 'fortran_order', 'shape'");
    }
  }

 private:
  [[noreturn]] void fail(const std::string& reason) const {
    throw FormatError(source_ + ": malformed .npy header: " + reason);
  }
  char peek() const {
    if (pos_ >= s_.size()) fail("unexpected end of the header");
    return s_[pos_];
  }
  void ws() {
    while (pos_ < s_.size() && (s_[pos_] == ' ' || s_[pos_] == '\t' || s_[pos_] == '\n')) ++pos_;
  }
  void expect(char c) {
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++pos_;
  }
  std::string str() {
    const char q = peek();
    if (q != '\'' && q != '"') fail("expected a quoted string");
    ++pos_;
    std::string out;
    while (peek() != q) {
      if (s_[pos_] == '\\') fail("escapes are not supported in header strings");
      out += s_[pos_++];
    }
    ++pos_;
    return out;
  }
  bool boolean() {
    if (s_.substr(pos_, 4) == "True") {
      pos_ += 4;
      return true;
    }
    if (s_.substr(pos_, 5) == "False") {
      pos_ += 5;
      return false;
    }
    fail("expected True or False for 'fortran_order'");
  }
  std::vector<std::int64_t> tuple() {
    expect('(');
    std::vector<std::int64_t> out;
    bool trailing_comma = false;
    for (;;) {
      ws();
      if (peek() == ')') break;
      if (peek() < '0' || peek() > '9') fail("expected a non-negative integer in 'shape'");
      std::int64_t v = 0;
      while (pos_ < s_.size() && s_[pos_] >= '0' && s_[pos_] <= '9') {
        const int digit = s_[pos_++] - '0';
        if (v > (std::numeric_limits<std::int64_t>::max() - digit) / 10) fail("a dimension of 'shape' is too large");
        v = v * 10 + digit;
      }
      if (pos_ < s_.size() && s_[pos_] == 'L') ++pos_;  // Python 2 long suffix
      out.push_back(v);
      ws();
      trailing_comma = false;
      if (peek() == ',') {
        ++pos_;
        trailing_comma = true;
        continue;
      }
      if (peek() == ')') break;
      fail("expected ',' or ')' in 'shape'");
    }
    if (out.size() == 1 && !trailing_comma) fail("a one-element 'shape' needs a trailing comma");
    ++pos_;  // ')'
    return out;
  }

  std::string_view s_;
  const std::string& source_;
  std::size_t pos_ = 0;
};

std::size_t item_size_of(const std::string& descr, const std::string& source) {
  if (descr.size() < 3) throw FormatError(source + ": unsupported dtype '" + descr + "'");
  const char order = descr[0];
  const char kind = descr[1];
  if (order != '<' && order != '>' && order != '|' && order != '=') {
    throw FormatError(source + ": unsupported dtype '" + descr + "' (no byte-order character)");
  }
  if (std::string_view("fiub").find(kind) == std::string_view::npos) {
    throw FormatError(source + ": unsupported dtype '" + descr + "' (only f, i, u, b kinds)");
  }
  std::size_t n = 0;
  for (std::size_t i = 2; i < descr.size(); ++i) {
    if (descr[i] < '0' || descr[i] > '9' || n > 64) {
      throw FormatError(source + ": unsupported dtype '" + descr + "'");
    }
    n = n * 10 + static_cast<std::size_t>(descr[i] - '0');
  }
  if (n != 1 && n != 2 && n != 4 && n != 8) throw FormatError(source + ": unsupported dtype '" + descr + "'");
  return n;
}

}  // namespace

NpyHeader parse_npy_header(const std::uint8_t* bytes, std::size_t size, const std::string& source) {
  static const std::uint8_t magic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
  if (size < 10 || std::memcmp(bytes, magic, 6) != 0) {
    throw FormatError(source + ": not a .npy file (no \\x93NUMPY magic string)");
  }
  NpyHeader h;
  h.major_version = bytes[6];
  h.minor_version = bytes[7];
  std::size_t len_bytes;
  if (h.major_version == 1 && h.minor_version == 0) {
    len_bytes = 2;
  } else if ((h.major_version == 2 || h.major_version == 3) && h.minor_version == 0) {
    len_bytes = 4;
  } else {
    throw FormatError(source + ": unsupported .npy format version " + std::to_string(h.major_version) + "." +
                      std::to_string(h.minor_version));
  }
  if (size < 8 + len_bytes) throw FormatError(source + ": truncated .npy header");
  std::size_t header_len = 0;
  for (std::size_t i = 0; i < len_bytes; ++i) header_len |= static_cast<std::size_t>(bytes[8 + i]) << (8 * i);
  h.data_offset = 8 + len_bytes + header_len;
  if (h.data_offset > size) {
    throw FormatError(source + ": truncated .npy header (" + std::to_string(h.data_offset) +
                      " header bytes announced, file has " + std::to_string(size) + ")");
  }
  const std::string_view text(reinterpret_cast<const char*>(bytes + 8 + len_bytes), header_len);
  for (char c : text) {
    if (static_cast<unsigned char>(c) >= 0x80 && h.major_version < 3) {
      throw FormatError(source + ": malformed .npy header: non-ASCII byte");
    }
  }
  HeaderParser(text, source).parse(h);
  h.item_size = item_size_of(h.descr, source);
  // Guard the size arithmetic against absurd shapes.
  std::size_t count = 1;
  for (auto d : h.shape) {
    const auto ud = static_cast<std::size_t>(d);
    if (ud != 0 && count > std::numeric_limits<std::size_t>::max() / ud / h.item_size) {
      throw FormatError(source + ": shape " + format_shape(h.shape) + " is too large");
    }
    count *= ud;
  }
  return h;
}

// ---------------------------------------------------------------- NpyArray

NpyArray NpyArray::open(const std::string& path) {
  NpyArray a;
  a.file_ = MappedFile::open(path);
  a.header_ = parse_npy_header(a.file_->data(), a.file_->size(), path);
  const std::size_t expected = a.header_.data_offset + a.header_.data_bytes();
  if (a.file_->size() != expected) {
    const bool shorter = a.file_->size() < expected;
    throw FormatError(path + ": " + (shorter ? "truncated" : "trailing bytes") + ": file has " +
                      std::to_string(a.file_->size()) + " bytes, its header " + a.header_.descr + " " +
                      format_shape(a.header_.shape) + " needs " + std::to_string(expected));
  }
  const std::uint8_t* p = a.file_->data() + a.header_.data_offset;
  if (a.header_.data_bytes() == 0) {
    a.data_ = p;
  } else if (reinterpret_cast<std::uintptr_t>(p) % a.header_.item_size != 0) {
    const std::size_t words = (a.header_.data_bytes() + 7) / 8;
    std::shared_ptr<std::uint64_t> copy(new std::uint64_t[words], std::default_delete<std::uint64_t[]>());
    std::memcpy(copy.get(), p, a.header_.data_bytes());
    a.data_ = copy.get();
    a.aligned_copy_ = std::move(copy);
  } else {
    a.data_ = p;
  }
  return a;
}

// ---------------------------------------------------------------- SHA-256

namespace {

constexpr std::uint32_t kRound[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};

inline std::uint32_t rotr(std::uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }

}  // namespace

Sha256::Sha256(bool allow_hardware)
    : h_{0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19},
      allow_hardware_(allow_hardware) {}

namespace detail {

void sha256_blocks_portable(std::uint32_t* state, const std::uint8_t* p, std::size_t n) {
  for (; n > 0; --n, p += 64) {
    std::uint32_t w[64];
    for (int i = 0; i < 16; ++i) {
      w[i] = (std::uint32_t{p[4 * i]} << 24) | (std::uint32_t{p[4 * i + 1]} << 16) |
             (std::uint32_t{p[4 * i + 2]} << 8) | std::uint32_t{p[4 * i + 3]};
    }
    for (int i = 16; i < 64; ++i) {
      const std::uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
      const std::uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
      w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    std::uint32_t a = state[0], b = state[1], c = state[2], d = state[3];
    std::uint32_t e = state[4], f = state[5], g = state[6], h = state[7];
    for (int i = 0; i < 64; ++i) {
      const std::uint32_t S1 = rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25);
      const std::uint32_t ch = (e & f) ^ (~e & g);
      const std::uint32_t t1 = h + S1 + ch + kRound[i] + w[i];
      const std::uint32_t S0 = rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22);
      const std::uint32_t maj = (a & b) ^ (a & c) ^ (b & c);
      const std::uint32_t t2 = S0 + maj;
      h = g;
      g = f;
      f = e;
      e = d + t1;
      d = c;
      c = b;
      b = a;
      a = t1 + t2;
    }
    state[0] += a;
    state[1] += b;
    state[2] += c;
    state[3] += d;
    state[4] += e;
    state[5] += f;
    state[6] += g;
    state[7] += h;
  }
}

#if SMC_SHA_NI

namespace {

// The x86 SHA extensions (Goldmont, Zen and later): sha256rnds2 does two
// rounds on the state held as the register pair ABEF / CDGH; sha256msg1 /
// sha256msg2 compute four words of the message schedule (the sigma0 and
// sigma1 parts). Compiled for these instructions only in this function and
// called only when CPUID reports them.
__attribute__((target("sha,sse4.1,ssse3"))) void blocks_sha_ni(std::uint32_t* state, const std::uint8_t* p,
                                                               std::size_t n) {
  // Big-endian words: reverse the bytes of each 32-bit lane.
  const __m128i bswap = _mm_set_epi64x(0x0c0d0e0f08090a0bULL, 0x0405060700010203ULL);
  // (a b c d), (e f g h) -> ABEF = lanes (f e b a), CDGH = lanes (h g d c).
  __m128i t = _mm_shuffle_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(state)), 0xB1);  // b a d c
  __m128i cdgh = _mm_shuffle_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(state + 4)), 0x1B);  // h g f e
  __m128i abef = _mm_alignr_epi8(t, cdgh, 8);
  cdgh = _mm_blend_epi16(cdgh, t, 0xF0);
  for (; n > 0; --n, p += 64) {
    const __m128i abef0 = abef, cdgh0 = cdgh;
    __m128i m[4];  // m[g % 4] = W[4g .. 4g+3] of the 4-round group g
    for (int g = 0; g < 16; ++g) {
      __m128i w;
      if (g < 4) {
        w = _mm_shuffle_epi8(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p + 16 * g)), bswap);
      } else {
        // W[t..t+3] = W[t-16..] + s0(W[t-15..]) + W[t-7..] + s1(W[t-2..]), t = 4g.
        __m128i x = _mm_sha256msg1_epu32(m[g % 4], m[(g + 1) % 4]);
        x = _mm_add_epi32(x, _mm_alignr_epi8(m[(g + 3) % 4], m[(g + 2) % 4], 4));
        w = _mm_sha256msg2_epu32(x, m[(g + 3) % 4]);
      }
      m[g % 4] = w;
      const __m128i wk = _mm_add_epi32(w, _mm_loadu_si128(reinterpret_cast<const __m128i*>(kRound + 4 * g)));
      cdgh = _mm_sha256rnds2_epu32(cdgh, abef, wk);  // rounds 4g, 4g+1: the new ABEF
      abef = _mm_sha256rnds2_epu32(abef, cdgh, _mm_shuffle_epi32(wk, 0x0E));  // rounds 4g+2, 4g+3
    }
    abef = _mm_add_epi32(abef, abef0);
    cdgh = _mm_add_epi32(cdgh, cdgh0);
  }
  // Back to (a b c d), (e f g h).
  t = _mm_shuffle_epi32(abef, 0x1B);    // a b e f
  cdgh = _mm_shuffle_epi32(cdgh, 0xB1);  // g h c d
  _mm_storeu_si128(reinterpret_cast<__m128i*>(state), _mm_blend_epi16(t, cdgh, 0xF0));
  _mm_storeu_si128(reinterpret_cast<__m128i*>(state + 4), _mm_alignr_epi8(cdgh, t, 8));
}

bool cpu_has_sha_ni() {
  unsigned a = 0, b = 0, c = 0, d = 0;
  if (__get_cpuid(1, &a, &b, &c, &d) == 0) return false;
  const bool ssse3 = (c >> 9) & 1u, sse41 = (c >> 19) & 1u;
  if (__get_cpuid_count(7, 0, &a, &b, &c, &d) == 0) return false;
  return ssse3 && sse41 && ((b >> 29) & 1u);
}

}  // namespace

bool sha256_hardware_available() {
  static const bool available = cpu_has_sha_ni();
  return available;
}

bool sha256_blocks_hardware(std::uint32_t* state, const std::uint8_t* p, std::size_t n) {
  if (!sha256_hardware_available()) return false;
  blocks_sha_ni(state, p, n);
  return true;
}

#else

bool sha256_hardware_available() { return false; }
bool sha256_blocks_hardware(std::uint32_t*, const std::uint8_t*, std::size_t) { return false; }

#endif

}  // namespace detail

void Sha256::blocks(const std::uint8_t* p, std::size_t n) {
  if (n == 0) return;
  if (!allow_hardware_ || !detail::sha256_blocks_hardware(h_.data(), p, n))
    detail::sha256_blocks_portable(h_.data(), p, n);
}

void Sha256::update(const void* data, std::size_t n) {
  const auto* p = static_cast<const std::uint8_t*>(data);
  total_ += n;
  if (buf_len_ > 0) {
    const std::size_t take = std::min(n, buf_.size() - buf_len_);
    std::memcpy(buf_.data() + buf_len_, p, take);
    buf_len_ += take;
    p += take;
    n -= take;
    if (buf_len_ == buf_.size()) {
      blocks(buf_.data(), 1);
      buf_len_ = 0;
    }
  }
  const std::size_t whole = n / 64;  // all whole blocks in one call: the state stays in registers
  blocks(p, whole);
  p += 64 * whole;
  n -= 64 * whole;
  if (n > 0) {
    std::memcpy(buf_.data(), p, n);
    buf_len_ = n;
  }
}

std::array<std::uint8_t, 32> Sha256::finish() {
  const std::uint64_t bits = total_ * 8;
  const std::uint8_t pad = 0x80;
  update(&pad, 1);
  const std::uint8_t zero = 0;
  while (buf_len_ != 56) update(&zero, 1);
  std::uint8_t len[8];
  for (int i = 0; i < 8; ++i) len[i] = static_cast<std::uint8_t>(bits >> (56 - 8 * i));
  update(len, 8);
  std::array<std::uint8_t, 32> out{};
  for (int i = 0; i < 8; ++i) {
    out[4 * i] = static_cast<std::uint8_t>(h_[i] >> 24);
    out[4 * i + 1] = static_cast<std::uint8_t>(h_[i] >> 16);
    out[4 * i + 2] = static_cast<std::uint8_t>(h_[i] >> 8);
    out[4 * i + 3] = static_cast<std::uint8_t>(h_[i]);
  }
  return out;
}

std::string Sha256::hex(const std::array<std::uint8_t, 32>& digest) {
  static const char* digits = "0123456789abcdef";
  std::string s(64, '0');
  for (std::size_t i = 0; i < 32; ++i) {
    s[2 * i] = digits[digest[i] >> 4];
    s[2 * i + 1] = digits[digest[i] & 15];
  }
  return s;
}

std::string sha256_hex(const void* data, std::size_t n) {
  Sha256 h;
  h.update(data, n);
  return Sha256::hex(h.finish());
}

}  // namespace sparsemocap
