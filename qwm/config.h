#pragma once
// Typed configuration: YAML files plus `key=value` overrides, filled into one plain struct per
// component. A struct says which fields it has by describing them to a FieldVisitor:
//
//   struct ReplayConfig {
//     int64_t capacity = 1'000'000;
//     double offline_ratio = 0.5;
//     void describe(FieldVisitor& v) {
//       v.field("capacity", capacity, "online ring-buffer size", at_least(1));
//       v.field("offline_ratio", offline_ratio, "share of demos per batch", between(0, 1));
//     }
//   };
//
// The same description loads YAML (unknown keys, wrong types and out-of-range values are errors
// that name the key, the value and the nearest valid key), dumps the resolved config back to YAML,
// and lists every key for the config reference. No YAML types leak out of this header.
#include <cstdint>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace qwm::config {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Inclusive numeric bounds of a field.
struct Limits {
  std::optional<double> min;
  std::optional<double> max;
};
inline Limits at_least(double min) { return {min, std::nullopt}; }
inline Limits between(double min, double max) { return {min, max}; }
inline Limits any_value() { return {}; }

// A field stored in a type of its own (an enum, "softmax(2.5)"), read and written as text.
struct TextCodec {
  std::function<std::string()> get;
  std::function<void(const std::string&)> set;  // throws std::invalid_argument on bad text
};

class FieldVisitor {
 public:
  virtual ~FieldVisitor() = default;
  virtual void field(const std::string& key, bool& value, const std::string& doc) = 0;
  virtual void field(const std::string& key, int& value, const std::string& doc, Limits limits) = 0;
  virtual void field(const std::string& key, int64_t& value, const std::string& doc,
                     Limits limits) = 0;
  virtual void field(const std::string& key, double& value, const std::string& doc,
                     Limits limits) = 0;
  // `choices` empty: any text.
  virtual void field(const std::string& key, std::string& value, const std::string& doc,
                     const std::vector<std::string>& choices) = 0;
  virtual void field(const std::string& key, std::vector<int64_t>& value, const std::string& doc,
                     Limits limits) = 0;
  virtual void field(const std::string& key, std::vector<std::string>& value,
                     const std::string& doc) = 0;
  virtual void text(const std::string& key, const TextCodec& codec, const std::string& doc) = 0;
  virtual void section(const std::string& key, const std::string& doc,
                       const std::function<void(FieldVisitor&)>& describe) = 0;

  // Conveniences with default arguments (virtual functions should not have defaults).
  void field(const std::string& key, int& value, const std::string& doc) {
    field(key, value, doc, any_value());
  }
  void field(const std::string& key, int64_t& value, const std::string& doc) {
    field(key, value, doc, any_value());
  }
  void field(const std::string& key, double& value, const std::string& doc) {
    field(key, value, doc, any_value());
  }
  void field(const std::string& key, std::string& value, const std::string& doc) {
    field(key, value, doc, std::vector<std::string>{});
  }
  template <class Struct>
  void section(const std::string& key, Struct& value, const std::string& doc) {
    section(key, doc, [&value](FieldVisitor& v) { value.describe(v); });
  }
};

// What one field looks like, for the reference docs and for "did you mean".
struct KeyInfo {
  std::string key;  // dotted path, e.g. "critic.ensemble"
  std::string type;
  std::string default_value;
  std::string doc;
};

using Describe = std::function<void(FieldVisitor&)>;

// Layered sources: YAML files merged left to right (maps merge deeply, everything else is
// replaced), then `key=value` overrides whose values are parsed as YAML (so `hidden=[256,256]`).
struct Sources {
  std::vector<std::string> files;
  std::vector<std::string> overrides;
};

// Fills the described struct from the sources; throws ConfigError on any problem.
void load(const Describe& describe, const Sources& sources);
// Same, from YAML text already in memory (tests, checkpoints).
void load_yaml_text(const Describe& describe, const std::string& yaml_text,
                    const std::vector<std::string>& overrides = {});
// The resolved config as YAML text (every field, with its doc as a comment when asked).
std::string dump(const Describe& describe, bool with_comments = false);
// Every key of the described struct with type, default and doc.
std::vector<KeyInfo> list_keys(const Describe& describe);

// Convenience wrappers for a struct with a describe() member.
template <class Struct>
Describe describer(Struct& value) {
  return [&value](FieldVisitor& v) { value.describe(v); };
}

// The nearest of `candidates` to `key` by edit distance (empty if none is close).
std::string nearest_key(const std::string& key, const std::vector<std::string>& candidates);

}  // namespace qwm::config
