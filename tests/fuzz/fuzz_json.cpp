// libFuzzer target: the strict JSON parser of manifest.json (cpp/src/json.cpp).
// Only sparsemocap::FormatError may leave parse(); anything else (another
// exception, a crash, a sanitizer report, a hang) is a finding.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "json.hpp"
#include "sparsemocap/errors.hpp"

namespace json = sparsemocap::detail::json;

namespace {

// Touch every value through its typed accessor, as the manifest checker does.
std::size_t walk(const json::Value& v, std::size_t depth) {
  std::size_t n = 1;
  switch (v.type()) {
    case json::Value::Type::Bool: n += v.as_bool() ? 1 : 0; break;
    case json::Value::Type::Number:
      if (v.is_integer()) n += static_cast<std::size_t>(v.as_integer() & 1);
      n += v.as_number() > 0 ? 1 : 0;
      break;
    case json::Value::Type::String: n += v.as_string().size(); break;
    case json::Value::Type::Array:
      for (const auto& item : v.as_array()) n += walk(item, depth + 1);
      break;
    case json::Value::Type::Object:
      for (const auto& [key, item] : v.as_object()) {
        if (v.find(key) == nullptr) __builtin_trap();  // every key must be found again
        n += walk(item, depth + 1);
      }
      break;
    case json::Value::Type::Null: break;
  }
  if (depth > json::kMaxDepth + 1) __builtin_trap();  // the depth limit held
  return n;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    const json::Value v = json::parse(text, "fuzz.json");
    volatile std::size_t sink = walk(v, 0);
    (void)sink;
  } catch (const sparsemocap::FormatError&) {
    // the documented refusal
  }
  return 0;
}
