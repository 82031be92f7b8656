// The private strict JSON parser (cpp/src/json.hpp).
#include <gtest/gtest.h>

#include <string>

#include "json.hpp"
#include "sparsemocap/errors.hpp"

namespace {

namespace json = sparsemocap::detail::json;
using json::Value;

std::string error_of(const std::string& text) {
  try {
    json::parse(text, "m.json");
  } catch (const sparsemocap::FormatError& e) {
    return e.what();
  }
  return "(accepted)";
}

TEST(Json, ParsesDocument) {
  const Value v = json::parse(R"( {"a": [1, -2.5, 3e2, 0, -0], "b": {"c": null, "d": true, "e": false},
                                  "s": "x\"\\\/\b\f\n\r\t\u00e9\ud83d\ude00", "big": 12345678901234} )");
  ASSERT_TRUE(v.is_object());
  const auto& a = v.find("a")->as_array();
  ASSERT_EQ(a.size(), 5u);
  EXPECT_TRUE(a[0].is_integer());
  EXPECT_EQ(a[0].as_integer(), 1);
  EXPECT_FALSE(a[1].is_integer());
  EXPECT_DOUBLE_EQ(a[1].as_number(), -2.5);
  EXPECT_FALSE(a[2].is_integer());  // an exponent makes it a non-integer literal
  EXPECT_DOUBLE_EQ(a[2].as_number(), 300.0);
  EXPECT_EQ(a[3].as_integer(), 0);
  EXPECT_EQ(a[4].as_integer(), 0);
  EXPECT_TRUE(v.find("b")->find("c")->is_null());
  EXPECT_TRUE(v.find("b")->find("d")->as_bool());
  EXPECT_FALSE(v.find("b")->find("e")->as_bool());
  EXPECT_EQ(v.find("s")->as_string(), "x\"\\/\b\f\n\r\t\xc3\xa9\xf0\x9f\x98\x80");
  EXPECT_EQ(v.find("big")->as_integer(), 12345678901234);
  EXPECT_EQ(v.find("missing"), nullptr);
  // Members keep document order.
  EXPECT_EQ(v.as_object()[0].first, "a");
  EXPECT_EQ(v.as_object()[3].first, "big");
  // Raw UTF-8 passes through.
  EXPECT_EQ(json::parse("\"caf\xc3\xa9\"").as_string(), "caf\xc3\xa9");
  EXPECT_TRUE(json::parse("[]").as_array().empty());
  EXPECT_TRUE(json::parse("{}").as_object().empty());
  EXPECT_EQ(json::parse("\n 7 \r\n").as_integer(), 7);
}

TEST(Json, IntegerOutsideInt64IsANumber) {
  const Value v = json::parse("[9223372036854775807, 9223372036854775808]");
  EXPECT_TRUE(v.as_array()[0].is_integer());
  EXPECT_FALSE(v.as_array()[1].is_integer());
  EXPECT_DOUBLE_EQ(v.as_array()[1].as_number(), 9223372036854775808.0);
}

TEST(Json, WrongTypeAccessThrowsLogicError) {
  const Value v = json::parse("\"text\"");
  EXPECT_THROW(v.as_number(), std::logic_error);
  EXPECT_THROW(v.as_array(), std::logic_error);
  EXPECT_STREQ(v.type_name(), "string");
}

TEST(Json, RefusesNonStrictInput) {
  struct Bad {
    const char* text;
    const char* reason;
  };
  const Bad cases[] = {
      {"", "empty document"},
      {"   ", "empty document"},
      {"{\"a\": 1,}", "trailing comma in an object"},
      {"[1, 2,]", "trailing comma in an array"},
      {"{'a': 1}", "expected a string key"},
      {"{\"a\" 1}", "expected ':'"},
      {"{\"a\": 1 \"b\": 2}", "expected ',' or '}'"},
      {"[1 2]", "expected ',' or ']'"},
      {"{\"a\": 1, \"a\": 2}", "duplicate key \"a\""},
      {"NaN", "NaN and Infinity"},
      {"[Infinity]", "NaN and Infinity"},
      {"[-Infinity]", "invalid number"},
      {"01", "leading zeros"},
      {"[1.]", "digit after '.'"},
      {"[.5]", "unexpected '.'"},
      {"[1e]", "digit in the exponent"},
      {"[+1]", "unexpected '+'"},
      {"1e400", "out of the range"},
      {"// c\n1", "unexpected '/'"},
      {"\"abc", "unterminated string"},
      {"\"a\tb\"", "unescaped control character"},
      {"\"\\x\"", "invalid escape"},
      {"\"\\u12x4\"", "invalid hex digit"},
      {"\"\\u12\"", "truncated \\u escape"},
      {"\"\\ud800\"", "unpaired UTF-16 high surrogate"},
      {"\"\\udc00\"", "unpaired UTF-16 low surrogate"},
      {"\"\xff\"", "invalid UTF-8"},
      {"\"\xc0\xaf\"", "overlong"},
      {"\"\xe2\x82\"", "invalid UTF-8 sequence"},
      {"\xef\xbb\xbf{}", "byte order mark"},
      {"tru", "invalid literal"},
      {"nul", "invalid literal"},
      {"{} {}", "unexpected text after"},
      {"[1, 2", "unexpected end of text inside an array"},
      {"{\"a\": ", "unexpected end of text, expected a value"},
  };
  for (const auto& c : cases) {
    const std::string err = error_of(c.text);
    EXPECT_NE(err.find(c.reason), std::string::npos) << "input: " << c.text << "\nerror: " << err;
    EXPECT_EQ(err.rfind("m.json:", 0), 0u) << err;
  }
}

TEST(Json, ReportsLineAndColumn) {
  EXPECT_EQ(error_of("{\n  \"a\": 1,\n  \"b\": x\n}"), "m.json:3:8: unexpected 'x', expected a value");
}

TEST(Json, DeepNestingIsRefusedNotACrash) {
  const std::string deep(100000, '[');
  EXPECT_NE(error_of(deep).find("nesting deeper than"), std::string::npos);
  std::string ok(json::kMaxDepth - 1, '[');
  ok += std::string(json::kMaxDepth - 1, ']');
  EXPECT_NO_THROW(json::parse(ok));
}

}  // namespace
