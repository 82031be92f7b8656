#include "json.hpp"

#include <charconv>
#include <cmath>
#include <stdexcept>
#include <system_error>

#include "sparsemocap/errors.hpp"

namespace sparsemocap::detail::json {

Value Value::make_bool(bool b) {
  Value v;
  v.type_ = Type::Bool;
  v.bool_ = b;
  return v;
}
Value Value::make_number(double d, bool is_integer, std::int64_t i) {
  Value v;
  v.type_ = Type::Number;
  v.number_ = d;
  v.is_integer_ = is_integer;
  v.integer_ = i;
  return v;
}
Value Value::make_string(std::string s) {
  Value v;
  v.type_ = Type::String;
  v.string_ = std::move(s);
  return v;
}
Value Value::make_array(Array a) {
  Value v;
  v.type_ = Type::Array;
  v.array_ = std::make_shared<const Array>(std::move(a));
  return v;
}
Value Value::make_object(Object o) {
  Value v;
  v.type_ = Type::Object;
  v.object_ = std::make_shared<const Object>(std::move(o));
  return v;
}

namespace {
[[noreturn]] void wrong_type(const char* want, const Value& v) {
  throw std::logic_error(std::string("json: expected ") + want + ", got " + v.type_name());
}
}  // namespace

bool Value::as_bool() const {
  if (!is_bool()) wrong_type("boolean", *this);
  return bool_;
}
double Value::as_number() const {
  if (!is_number()) wrong_type("number", *this);
  return number_;
}
std::int64_t Value::as_integer() const {
  if (!is_integer()) wrong_type("integer", *this);
  return integer_;
}
const std::string& Value::as_string() const {
  if (!is_string()) wrong_type("string", *this);
  return string_;
}
const Value::Array& Value::as_array() const {
  if (!is_array()) wrong_type("array", *this);
  return *array_;
}
const Value::Object& Value::as_object() const {
  if (!is_object()) wrong_type("object", *this);
  return *object_;
}
const Value* Value::find(std::string_view key) const {
  if (!is_object()) return nullptr;
  for (const auto& m : *object_) {
    if (m.first == key) return &m.second;
  }
  return nullptr;
}
const char* Value::type_name() const {
  switch (type_) {
    case Type::Null: return "null";
    case Type::Bool: return "boolean";
    case Type::Number: return is_integer_ ? "integer" : "number";
    case Type::String: return "string";
    case Type::Array: return "array";
    case Type::Object: return "object";
  }
  return "?";
}

namespace {

class Parser {
 public:
  Parser(std::string_view text, const std::string& source) : s_(text), source_(source) {}

  Value document() {
    if (s_.size() >= 3 && static_cast<unsigned char>(s_[0]) == 0xEF &&
        static_cast<unsigned char>(s_[1]) == 0xBB && static_cast<unsigned char>(s_[2]) == 0xBF) {
      fail("a byte order mark is not allowed in JSON text");
    }
    skip_ws();
    if (at_end()) fail("empty document, expected a JSON value");
    Value v = value(0);
    skip_ws();
    if (!at_end()) fail("unexpected text after the JSON value");
    return v;
  }

 private:
  [[noreturn]] void fail(const std::string& reason) const { fail_at(pos_, reason); }

  [[noreturn]] void fail_at(std::size_t at, const std::string& reason) const {
    std::size_t line = 1, col = 1;
    for (std::size_t i = 0; i < at && i < s_.size(); ++i) {
      if (s_[i] == '\n') {
        ++line;
        col = 1;
      } else if ((static_cast<unsigned char>(s_[i]) & 0xC0) != 0x80) {
        ++col;  // count characters, not UTF-8 continuation bytes
      }
    }
    throw FormatError(source_ + ":" + std::to_string(line) + ":" + std::to_string(col) + ": " + reason);
  }

  bool at_end() const { return pos_ >= s_.size(); }
  char peek() const { return s_[pos_]; }

  void skip_ws() {
    while (!at_end()) {
      const char c = peek();
      if (c == ' ' || c == '\t' || c == '\n' || c == '\r') {
        ++pos_;
      } else {
        break;
      }
    }
  }

  static std::string describe(char c) {
    const auto u = static_cast<unsigned char>(c);
    if (u >= 0x20 && u < 0x7F) return std::string("'") + c + "'";
    char buf[8];
    const char* hex = "0123456789abcdef";
    buf[0] = '0';
    buf[1] = 'x';
    buf[2] = hex[u >> 4];
    buf[3] = hex[u & 15];
    buf[4] = 0;
    return std::string("byte ") + buf;
  }

  Value value(std::size_t depth) {
    if (depth >= kMaxDepth) fail("nesting deeper than " + std::to_string(kMaxDepth) + " levels");
    if (at_end()) fail("unexpected end of text, expected a value");
    const char c = peek();
    switch (c) {
      case '{': return object(depth);
      case '[': return array(depth);
      case '"': return Value::make_string(string());
      case 't': literal("true"); return Value::make_bool(true);
      case 'f': literal("false"); return Value::make_bool(false);
      case 'n': literal("null"); return Value();
      default:
        if (c == '-' || (c >= '0' && c <= '9')) return number();
        if (c == 'N' || c == 'I') fail("NaN and Infinity are not JSON numbers");
        fail("unexpected " + describe(c) + ", expected a value");
    }
  }

  void literal(std::string_view word) {
    if (s_.substr(pos_, word.size()) != word) fail("invalid literal, expected '" + std::string(word) + "'");
    pos_ += word.size();
  }

  Value object(std::size_t depth) {
    ++pos_;  // '{'
    Value::Object members;
    skip_ws();
    if (!at_end() && peek() == '}') {
      ++pos_;
      return Value::make_object(std::move(members));
    }
    for (;;) {
      skip_ws();
      if (at_end()) fail("unexpected end of text inside an object");
      if (peek() != '"') {
        fail(peek() == '}' ? "trailing comma in an object" : "expected a string key, got " + describe(peek()));
      }
      const std::size_t key_at = pos_;
      std::string key = string();
      for (const auto& m : members) {
        if (m.first == key) fail_at(key_at, "duplicate key \"" + key + "\"");
      }
      skip_ws();
      if (at_end() || peek() != ':') fail("expected ':' after an object key");
      ++pos_;
      skip_ws();
      Value v = value(depth + 1);
      members.emplace_back(std::move(key), std::move(v));
      skip_ws();
      if (at_end()) fail("unexpected end of text inside an object");
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      if (peek() == '}') {
        ++pos_;
        return Value::make_object(std::move(members));
      }
      fail("expected ',' or '}' in an object, got " + describe(peek()));
    }
  }

  Value array(std::size_t depth) {
    ++pos_;  // '['
    Value::Array items;
    skip_ws();
    if (!at_end() && peek() == ']') {
      ++pos_;
      return Value::make_array(std::move(items));
    }
    for (;;) {
      skip_ws();
      if (!at_end() && peek() == ']') fail("trailing comma in an array");
      items.push_back(value(depth + 1));
      skip_ws();
      if (at_end()) fail("unexpected end of text inside an array");
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      if (peek() == ']') {
        ++pos_;
        return Value::make_array(std::move(items));
      }
      fail("expected ',' or ']' in an array, got " + describe(peek()));
    }
  }

  unsigned hex4() {
    if (s_.size() - pos_ < 4) fail("truncated \\u escape");
    unsigned v = 0;
    for (int i = 0; i < 4; ++i) {
      const char c = s_[pos_++];
      v <<= 4;
      if (c >= '0' && c <= '9') {
        v |= static_cast<unsigned>(c - '0');
      } else if (c >= 'a' && c <= 'f') {
        v |= static_cast<unsigned>(c - 'a' + 10);
      } else if (c >= 'A' && c <= 'F') {
        v |= static_cast<unsigned>(c - 'A' + 10);
      } else {
        --pos_;
        fail("invalid hex digit in a \\u escape");
      }
    }
    return v;
  }

  static void append_utf8(std::string& out, unsigned cp) {
    if (cp < 0x80) {
      out += static_cast<char>(cp);
    } else if (cp < 0x800) {
      out += static_cast<char>(0xC0 | (cp >> 6));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    } else if (cp < 0x10000) {
      out += static_cast<char>(0xE0 | (cp >> 12));
      out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    } else {
      out += static_cast<char>(0xF0 | (cp >> 18));
      out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
      out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
      out += static_cast<char>(0x80 | (cp & 0x3F));
    }
  }

  // Validate one UTF-8 sequence starting at pos_ and copy it to out.
  void utf8_char(std::string& out) {
    const auto b0 = static_cast<unsigned char>(s_[pos_]);
    std::size_t len;
    unsigned cp;
    if (b0 < 0x80) {
      len = 1;
      cp = b0;
    } else if ((b0 & 0xE0) == 0xC0) {
      len = 2;
      cp = b0 & 0x1Fu;
    } else if ((b0 & 0xF0) == 0xE0) {
      len = 3;
      cp = b0 & 0x0Fu;
    } else if ((b0 & 0xF8) == 0xF0) {
      len = 4;
      cp = b0 & 0x07u;
    } else {
      fail("invalid UTF-8 byte");
    }
    if (s_.size() - pos_ < len) fail("truncated UTF-8 sequence");
    for (std::size_t i = 1; i < len; ++i) {
      const auto b = static_cast<unsigned char>(s_[pos_ + i]);
      if ((b & 0xC0) != 0x80) fail("invalid UTF-8 sequence");
      cp = (cp << 6) | (b & 0x3Fu);
    }
    static const unsigned min_cp[5] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < min_cp[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) {
      fail("invalid UTF-8 sequence (overlong, surrogate or out of range)");
    }
    out.append(s_.data() + pos_, len);
    pos_ += len;
  }

  std::string string() {
    ++pos_;  // opening quote
    std::string out;
    for (;;) {
      if (at_end()) fail("unterminated string");
      const char c = peek();
      if (c == '"') {
        ++pos_;
        return out;
      }
      if (static_cast<unsigned char>(c) < 0x20) fail("unescaped control character in a string");
      if (c != '\\') {
        utf8_char(out);
        continue;
      }
      ++pos_;
      if (at_end()) fail("unterminated escape in a string");
      const char e = s_[pos_++];
      switch (e) {
        case '"': out += '"'; break;
        case '\\': out += '\\'; break;
        case '/': out += '/'; break;
        case 'b': out += '\b'; break;
        case 'f': out += '\f'; break;
        case 'n': out += '\n'; break;
        case 'r': out += '\r'; break;
        case 't': out += '\t'; break;
        case 'u': {
          unsigned cp = hex4();
          if (cp >= 0xD800 && cp <= 0xDBFF) {
            if (s_.size() - pos_ < 2 || s_[pos_] != '\\' || s_[pos_ + 1] != 'u') {
              fail("unpaired UTF-16 high surrogate in a \\u escape");
            }
            pos_ += 2;
            const unsigned lo = hex4();
            if (lo < 0xDC00 || lo > 0xDFFF) fail("invalid UTF-16 low surrogate in a \\u escape");
            cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
          } else if (cp >= 0xDC00 && cp <= 0xDFFF) {
            fail("unpaired UTF-16 low surrogate in a \\u escape");
          }
          append_utf8(out, cp);
          break;
        }
        default:
          --pos_;
          fail("invalid escape \\" + std::string(1, e) + " in a string");
      }
    }
  }

  static bool is_digit(char c) { return c >= '0' && c <= '9'; }

  Value number() {
    const std::size_t start = pos_;
    if (peek() == '-') ++pos_;
    if (at_end() || !is_digit(peek())) fail("invalid number, expected a digit");
    if (peek() == '0') {
      ++pos_;
      if (!at_end() && is_digit(peek())) fail_at(start, "leading zeros are not allowed in a number");
    } else {
      while (!at_end() && is_digit(peek())) ++pos_;
    }
    bool integral = true;
    if (!at_end() && peek() == '.') {
      integral = false;
      ++pos_;
      if (at_end() || !is_digit(peek())) fail("invalid number, expected a digit after '.'");
      while (!at_end() && is_digit(peek())) ++pos_;
    }
    if (!at_end() && (peek() == 'e' || peek() == 'E')) {
      integral = false;
      ++pos_;
      if (!at_end() && (peek() == '+' || peek() == '-')) ++pos_;
      if (at_end() || !is_digit(peek())) fail("invalid number, expected a digit in the exponent");
      while (!at_end() && is_digit(peek())) ++pos_;
    }
    const char* first = s_.data() + start;
    const char* last = s_.data() + pos_;
    double d = 0.0;
    const auto rd = std::from_chars(first, last, d);
    if (rd.ec == std::errc::result_out_of_range || (rd.ec == std::errc() && !std::isfinite(d))) {
      fail_at(start, "number out of the range of a double");
    }
    if (rd.ec != std::errc() || rd.ptr != last) fail_at(start, "invalid number");
    std::int64_t i = 0;
    bool is_int = false;
    if (integral) {
      const auto ri = std::from_chars(first, last, i);
      is_int = ri.ec == std::errc() && ri.ptr == last;
    }
    return Value::make_number(d, is_int, i);
  }

  std::string_view s_;
  const std::string& source_;
  std::size_t pos_ = 0;
};

}  // namespace

Value parse(std::string_view text, const std::string& source) { return Parser(text, source).document(); }

}  // namespace sparsemocap::detail::json
