// Private: a small strict JSON (RFC 8259) parser for manifest.json.
//
// Strict means: UTF-8 input without byte order mark; no comments, trailing
// commas, single quotes, NaN/Infinity, leading zeros or unescaped control
// characters; string escapes checked (\uXXXX surrogates must pair); a
// duplicate key in an object is an error; numbers must fit a double; nesting
// deeper than kMaxDepth is refused (no stack exhaustion on hostile input).
// Errors are sparsemocap::FormatError "source:line:column: reason".
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace sparsemocap::detail::json {

constexpr std::size_t kMaxDepth = 256;

class Value {
 public:
  enum class Type { Null, Bool, Number, String, Array, Object };
  using Array = std::vector<Value>;
  using Member = std::pair<std::string, Value>;
  using Object = std::vector<Member>;  // in document order

  Value() = default;  // null
  static Value make_bool(bool b);
  static Value make_number(double d, bool is_integer, std::int64_t i);
  static Value make_string(std::string s);
  static Value make_array(Array a);
  static Value make_object(Object o);

  Type type() const { return type_; }
  bool is_null() const { return type_ == Type::Null; }
  bool is_bool() const { return type_ == Type::Bool; }
  bool is_number() const { return type_ == Type::Number; }
  /// A number written without fraction or exponent that fits an int64.
  bool is_integer() const { return type_ == Type::Number && is_integer_; }
  bool is_string() const { return type_ == Type::String; }
  bool is_array() const { return type_ == Type::Array; }
  bool is_object() const { return type_ == Type::Object; }

  // Accessors; each throws std::logic_error on the wrong type (callers check).
  bool as_bool() const;
  double as_number() const;
  std::int64_t as_integer() const;
  const std::string& as_string() const;
  const Array& as_array() const;
  const Object& as_object() const;

  /// Member of an object by key, or nullptr (also when not an object).
  const Value* find(std::string_view key) const;

  /// "null", "boolean", "number", "string", "array", "object".
  const char* type_name() const;

 private:
  Type type_ = Type::Null;
  bool bool_ = false;
  bool is_integer_ = false;
  double number_ = 0.0;
  std::int64_t integer_ = 0;
  std::string string_;
  std::shared_ptr<const Array> array_;
  std::shared_ptr<const Object> object_;
};

/// Parse a whole document (one value, surrounded by optional whitespace).
/// `source` names the text in error messages (usually the file path).
Value parse(std::string_view text, const std::string& source = "<json>");

}  // namespace sparsemocap::detail::json
