#include "qwm/config.h"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

namespace qwm::config {
namespace {

std::string join_key(const std::string& prefix, const std::string& key) {
  return prefix.empty() ? key : prefix + "." + key;
}

// One line of YAML for an error message.
std::string show(const YAML::Node& node) {
  YAML::Emitter out;
  out << YAML::Flow << node;
  std::string text = out.c_str();
  std::replace(text.begin(), text.end(), '\n', ' ');
  return text.empty() ? "(nothing)" : text;
}

std::string format_number(double value) { return fmt::format("{}", value); }

// yaml-cpp's messages quote the offending character, which may be a newline: escaped here, so
// that an error stays one line.
std::string one_line(const std::string& text) {
  std::string out;
  for (const char c : text) {
    if (c == '\n') out += "\\n";
    else if (c == '\r') out += "\\r";
    else if (c == '\t') out += "\\t";
    else if (static_cast<unsigned char>(c) < 0x20) out += fmt::format("\\x{:02x}", static_cast<int>(c));
    else out += c;
  }
  return out;
}

// A map key of the YAML as text. YAML allows any node as a key (`? [a, b]: 1`, `~: 1`); a config
// key must be a name.
std::string key_text(const YAML::Node& key, const std::string& where) {
  if (!key.IsScalar())
    throw ConfigError(fmt::format("{}: config key {} is not a name", where, show(key)));
  return key.Scalar();
}

std::string describe_limits(const Limits& limits) {
  if (limits.min && limits.max)
    return fmt::format("between {} and {}", format_number(*limits.min), format_number(*limits.max));
  if (limits.min) return fmt::format(">= {}", format_number(*limits.min));
  if (limits.max) return fmt::format("<= {}", format_number(*limits.max));
  return "any value";
}

std::string join(const std::vector<std::string>& items, const std::string& separator) {
  std::string out;
  for (size_t i = 0; i < items.size(); ++i) out += (i ? separator : "") + items[i];
  return out;
}

size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] != b[j - 1])});
      diagonal = above;
    }
  }
  return row[b.size()];
}

std::string last_segment(const std::string& key) {
  const auto dot = key.rfind('.');
  return dot == std::string::npos ? key : key.substr(dot + 1);
}

// ---------------------------------------------------------------------------------------------
// Listing keys (types, defaults, docs).

class KeyLister final : public FieldVisitor {
 public:
  explicit KeyLister(std::vector<KeyInfo>& keys, std::string prefix = "")
      : keys_(keys), prefix_(std::move(prefix)) {}
  using FieldVisitor::field;
  using FieldVisitor::section;

  void field(const std::string& key, bool& value, const std::string& doc) override {
    add(key, "bool", value ? "true" : "false", doc);
  }
  void field(const std::string& key, int& value, const std::string& doc, Limits limits) override {
    add(key, "int", std::to_string(value), with_limits(doc, limits));
  }
  void field(const std::string& key, int64_t& value, const std::string& doc,
             Limits limits) override {
    add(key, "int", std::to_string(value), with_limits(doc, limits));
  }
  void field(const std::string& key, double& value, const std::string& doc,
             Limits limits) override {
    add(key, "float", format_number(value), with_limits(doc, limits));
  }
  void field(const std::string& key, std::string& value, const std::string& doc,
             const std::vector<std::string>& choices) override {
    add(key, "string", value,
        choices.empty() ? doc : fmt::format("{} (one of: {})", doc, join(choices, ", ")));
  }
  void field(const std::string& key, std::vector<int64_t>& value, const std::string& doc,
             Limits limits) override {
    std::vector<std::string> items;
    for (auto item : value) items.push_back(std::to_string(item));
    add(key, "list of int", "[" + join(items, ", ") + "]", with_limits(doc, limits));
  }
  void field(const std::string& key, std::vector<std::string>& value,
             const std::string& doc) override {
    add(key, "list of string", "[" + join(value, ", ") + "]", doc);
  }
  void text(const std::string& key, const TextCodec& codec, const std::string& doc) override {
    add(key, "string", codec.get(), doc);
  }
  void section(const std::string& key, const std::string&,
               const std::function<void(FieldVisitor&)>& describe) override {
    KeyLister child(keys_, join_key(prefix_, key));
    describe(child);
  }

 private:
  static std::string with_limits(const std::string& doc, const Limits& limits) {
    return (limits.min || limits.max) ? fmt::format("{} ({})", doc, describe_limits(limits)) : doc;
  }
  void add(const std::string& key, std::string type, std::string value, std::string doc) {
    keys_.push_back({join_key(prefix_, key), std::move(type), std::move(value), std::move(doc)});
  }
  std::vector<KeyInfo>& keys_;
  std::string prefix_;
};

std::vector<std::string> key_names(const Describe& describe) {
  std::vector<std::string> names;
  for (const auto& info : list_keys(describe)) names.push_back(info.key);
  return names;
}

// ---------------------------------------------------------------------------------------------
// Loading.

class Loader final : public FieldVisitor {
 public:
  Loader(YAML::Node node, std::string prefix, const std::vector<std::string>& all_keys)
      : node_(std::move(node)), prefix_(std::move(prefix)), all_keys_(all_keys) {}
  using FieldVisitor::field;
  using FieldVisitor::section;

  void field(const std::string& key, bool& value, const std::string&) override {
    if (auto node = take(key)) value = convert<bool>(key, *node, "true or false");
  }
  void field(const std::string& key, int& value, const std::string&, Limits limits) override {
    if (auto node = take(key)) {
      const auto parsed = convert<int64_t>(key, *node, "an integer");
      check_limits(key, static_cast<double>(parsed), *node, limits);
      value = static_cast<int>(parsed);
    }
  }
  void field(const std::string& key, int64_t& value, const std::string&, Limits limits) override {
    if (auto node = take(key)) {
      value = convert<int64_t>(key, *node, "an integer");
      check_limits(key, static_cast<double>(value), *node, limits);
    }
  }
  void field(const std::string& key, double& value, const std::string&, Limits limits) override {
    if (auto node = take(key)) {
      value = convert<double>(key, *node, "a number");
      if (!std::isfinite(value))
        fail(key, *node, "must be a finite number");
      check_limits(key, value, *node, limits);
    }
  }
  void field(const std::string& key, std::string& value, const std::string&,
             const std::vector<std::string>& choices) override {
    if (auto node = take(key)) {
      const auto parsed = convert<std::string>(key, *node, "a string");
      if (!choices.empty() && std::find(choices.begin(), choices.end(), parsed) == choices.end()) {
        const auto near = nearest_key(parsed, choices);
        fail(key, *node,
             fmt::format("must be one of {}{}", join(choices, ", "),
                         near.empty() ? "" : fmt::format(" (did you mean '{}'?)", near)));
      }
      value = parsed;
    }
  }
  void field(const std::string& key, std::vector<int64_t>& value, const std::string&,
             Limits limits) override {
    if (auto node = take(key)) {
      if (!node->IsSequence()) fail(key, *node, "must be a list of integers, e.g. [256, 256]");
      std::vector<int64_t> parsed;
      for (const auto& item : *node) {
        parsed.push_back(convert<int64_t>(key, item, "a list of integers"));
        check_limits(key, static_cast<double>(parsed.back()), item, limits);
      }
      value = parsed;
    }
  }
  void field(const std::string& key, std::vector<std::string>& value,
             const std::string&) override {
    if (auto node = take(key)) {
      std::vector<std::string> parsed;
      if (node->IsSequence()) {
        for (const auto& item : *node) parsed.push_back(convert<std::string>(key, item, "a string"));
      } else {
        // A scalar is a comma-separated list, so that `cameras=agentview,robot0_eye_in_hand` works.
        std::stringstream in(convert<std::string>(key, *node, "a list of strings"));
        for (std::string item; std::getline(in, item, ',');)
          if (!item.empty()) parsed.push_back(item);
      }
      value = parsed;
    }
  }
  void text(const std::string& key, const TextCodec& codec, const std::string&) override {
    if (auto node = take(key)) {
      const auto parsed = convert<std::string>(key, *node, "a string");
      try {
        codec.set(parsed);
      } catch (const std::exception& e) {
        fail(key, *node, e.what());
      }
    }
  }
  void section(const std::string& key, const std::string&,
               const std::function<void(FieldVisitor&)>& describe) override {
    YAML::Node child;
    if (auto node = take(key)) {
      if (!node->IsMap()) fail(key, *node, "is a section: give it as a map of keys");
      child.reset(*node);
    }
    Loader loader(child, join_key(prefix_, key), all_keys_);
    describe(loader);
    loader.reject_unknown_keys();
  }

  void reject_unknown_keys() const {
    if (!node_.IsDefined() || node_.IsNull()) return;
    for (const auto& entry : node_) {
      const auto key = key_text(entry.first, where());
      if (known_.count(key)) continue;
      // Report the first leaf beneath an unknown section, so that "critc.ensemble" suggests
      // "critic.ensemble".
      std::string path = join_key(prefix_, key);
      YAML::Node value = entry.second;
      while (value.IsMap() && value.size() > 0) {
        const auto first = value.begin();
        path += "." + key_text(first->first, path);
        YAML::Node next = first->second;
        value.reset(next);
      }
      const auto near = nearest_key(path, all_keys_);
      throw ConfigError(fmt::format("unknown config key '{}'{}; run 'qwm config keys' to list them",
                                    path,
                                    near.empty() ? "" : fmt::format(" (did you mean '{}'?)", near)));
    }
  }

 private:
  std::optional<YAML::Node> take(const std::string& key) {
    known_.insert(key);
    if (!node_.IsDefined() || !node_.IsMap()) return std::nullopt;
    YAML::Node child = node_[key];
    if (!child.IsDefined()) return std::nullopt;
    if (child.IsNull()) fail(key, child, "has no value");
    return child;
  }

  template <class T>
  T convert(const std::string& key, const YAML::Node& node, const std::string& expected) const {
    if (!node.IsScalar()) fail(key, node, "must be " + expected);
    try {
      return node.as<T>();
    } catch (const YAML::Exception&) {
      fail(key, node, "must be " + expected);
    }
  }

  void check_limits(const std::string& key, double value, const YAML::Node& node,
                    const Limits& limits) const {
    if ((limits.min && value < *limits.min) || (limits.max && value > *limits.max))
      fail(key, node, "is out of range: must be " + describe_limits(limits));
  }

  std::string where() const { return prefix_.empty() ? "config" : "config section '" + prefix_ + "'"; }

  [[noreturn]] void fail(const std::string& key, const YAML::Node& node,
                         const std::string& what) const {
    throw ConfigError(
        fmt::format("config key '{}' = {} {}", join_key(prefix_, key), show(node), what));
  }

  YAML::Node node_;
  std::string prefix_;
  const std::vector<std::string>& all_keys_;
  std::set<std::string> known_;
};

// ---------------------------------------------------------------------------------------------
// Dumping.

// Text that YAML would read back as something other than a string gets quotes.
bool needs_quotes(const std::string& text) {
  if (text.empty()) return true;
  try {
    const YAML::Node node = YAML::Load(text);
    if (!node.IsScalar()) return true;
    double number;
    bool flag;
    return YAML::convert<double>::decode(node, number) || YAML::convert<bool>::decode(node, flag) ||
           text == "~" || text == "null";
  } catch (const YAML::Exception&) {
    return true;
  }
}

class Dumper final : public FieldVisitor {
 public:
  Dumper(YAML::Emitter& out, bool with_comments) : out_(out), with_comments_(with_comments) {}
  using FieldVisitor::field;
  using FieldVisitor::section;

  void field(const std::string& key, bool& value, const std::string& doc) override {
    emit(key, value, doc);
  }
  void field(const std::string& key, int& value, const std::string& doc, Limits) override {
    emit(key, value, doc);
  }
  void field(const std::string& key, int64_t& value, const std::string& doc, Limits) override {
    emit(key, value, doc);
  }
  void field(const std::string& key, double& value, const std::string& doc, Limits) override {
    std::string text = format_number(value);
    if (text.find_first_of(".e") == std::string::npos) text += ".0";  // stays a float
    emit(key, text, doc);  // shortest text that reads back to the same double
  }
  void field(const std::string& key, std::string& value, const std::string& doc,
             const std::vector<std::string>&) override {
    emit_string(key, value, doc);
  }
  void field(const std::string& key, std::vector<int64_t>& value, const std::string& doc,
             Limits) override {
    out_ << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (auto item : value) out_ << item;
    out_ << YAML::EndSeq;
    comment(doc);
  }
  void field(const std::string& key, std::vector<std::string>& value,
             const std::string& doc) override {
    out_ << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (const auto& item : value) {
      if (needs_quotes(item)) out_ << YAML::DoubleQuoted;
      out_ << item;
    }
    out_ << YAML::EndSeq;
    comment(doc);
  }
  void text(const std::string& key, const TextCodec& codec, const std::string& doc) override {
    emit_string(key, codec.get(), doc);
  }
  void section(const std::string& key, const std::string& doc,
               const std::function<void(FieldVisitor&)>& describe) override {
    out_ << YAML::Key << key;
    comment(doc);
    out_ << YAML::Value << YAML::BeginMap;
    describe(*this);
    out_ << YAML::EndMap;
  }

 private:
  template <class T>
  void emit(const std::string& key, const T& value, const std::string& doc) {
    out_ << YAML::Key << key << YAML::Value << value;
    comment(doc);
  }
  void emit_string(const std::string& key, const std::string& value, const std::string& doc) {
    out_ << YAML::Key << key << YAML::Value;
    if (needs_quotes(value)) out_ << YAML::DoubleQuoted;
    out_ << value;
    comment(doc);
  }
  void comment(const std::string& doc) {
    if (with_comments_ && !doc.empty()) out_ << YAML::Comment(doc);
  }
  YAML::Emitter& out_;
  bool with_comments_;
};

// ---------------------------------------------------------------------------------------------
// Sources.

// YAML forbids a key twice in one map; yaml-cpp keeps both, and the second would silently win.
void reject_duplicate_keys(const YAML::Node& node, const std::string& origin, const std::string& prefix) {
  if (!node.IsMap()) return;
  std::set<std::string> seen;
  for (const auto& entry : node) {
    const auto key = entry.first.IsScalar() ? entry.first.Scalar() : show(entry.first);
    if (!seen.insert(key).second)
      throw ConfigError(fmt::format("{}: key '{}{}' appears twice in one map", origin, prefix, key));
    reject_duplicate_keys(entry.second, origin, prefix + key + ".");
  }
}

YAML::Node parse_yaml(const std::string& text, const std::string& origin) {
  try {
    YAML::Node node = YAML::Load(text);
    if (node.IsNull() || !node.IsDefined()) return YAML::Node(YAML::NodeType::Map);
    if (!node.IsMap())
      throw ConfigError(fmt::format("{}: a config must be a map of keys, got {}", origin, show(node)));
    reject_duplicate_keys(node, origin, "");
    return node;
  } catch (const YAML::ParserException& e) {
    throw ConfigError(fmt::format("{}: not valid YAML (line {}, column {}: {})", origin,
                                  e.mark.line + 1, e.mark.column + 1, one_line(e.msg)));
  }
}

YAML::Node read_yaml_file(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec))
    throw ConfigError(fmt::format("config file '{}' is a directory, not a YAML file", path));
  std::ifstream in(path);
  if (!in) throw ConfigError(fmt::format("cannot read config file '{}': check the path", path));
  std::stringstream text;
  text << in.rdbuf();
  return parse_yaml(text.str(), path);
}

// Maps merge key by key; anything else in `over` replaces what `base` had.
void merge_into(YAML::Node base, const YAML::Node& over, const std::string& origin) {
  for (const auto& entry : over) {
    const auto key = key_text(entry.first, origin);
    YAML::Node existing = base[key];
    if (existing.IsDefined() && existing.IsMap() && entry.second.IsMap()) {
      merge_into(existing, entry.second, origin);
    } else {
      base[key] = YAML::Clone(entry.second);
    }
  }
}

void apply_override(YAML::Node root, const std::string& assignment) {
  const auto equals = assignment.find('=');
  if (equals == std::string::npos || equals == 0)
    throw ConfigError(fmt::format(
        "override '{}' is not of the form key=value (e.g. critic.ensemble_size=10)", assignment));
  const std::string key = assignment.substr(0, equals);
  const std::string value_text = assignment.substr(equals + 1);
  std::vector<std::string> segments;
  std::stringstream in(key);
  for (std::string segment; std::getline(in, segment, '.');) {
    if (segment.empty())
      throw ConfigError(fmt::format("override '{}': '{}' is not a valid key", assignment, key));
    segments.push_back(segment);
  }
  if (key.back() == '.')
    throw ConfigError(fmt::format("override '{}': '{}' is not a valid key", assignment, key));
  YAML::Node value;
  try {
    value = YAML::Load(value_text);
  } catch (const YAML::ParserException& e) {
    throw ConfigError(fmt::format("override '{}': the value is not valid YAML ({})", assignment,
                                  one_line(e.msg)));
  }
  YAML::Node current;
  current.reset(root);
  for (size_t i = 0; i + 1 < segments.size(); ++i) {
    YAML::Node next = current[segments[i]];
    if (!next.IsDefined() || next.IsNull()) {
      current[segments[i]] = YAML::Node(YAML::NodeType::Map);
      next.reset(current[segments[i]]);
    } else if (!next.IsMap()) {
      throw ConfigError(fmt::format("override '{}': '{}' is a value, not a section", assignment,
                                    join(std::vector<std::string>(segments.begin(),
                                                                  segments.begin() + i + 1),
                                         ".")));
    }
    current.reset(next);
  }
  current[segments.back()] = value;
}

void load_tree(const Describe& describe, YAML::Node tree) {
  const auto all_keys = key_names(describe);
  Loader loader(tree, "", all_keys);
  describe(loader);
  loader.reject_unknown_keys();
}

}  // namespace

std::string nearest_key(const std::string& key, const std::vector<std::string>& candidates) {
  std::string best;
  size_t best_distance = std::max<size_t>(2, key.size() / 3) + 1;
  for (const auto& candidate : candidates) {
    const size_t distance = edit_distance(key, candidate);
    if (distance < best_distance) {
      best_distance = distance;
      best = candidate;
    }
  }
  if (!best.empty()) return best;
  // A dropped suffix, typo or not: critic.hidden or critic.ensembel for critic.hidden_sizes or
  // critic.ensemble_size (the candidate cut at a '_' of its last segment).
  for (const auto& candidate : candidates)
    for (size_t cut = candidate.find('_', candidate.rfind('.') + 1); cut != std::string::npos;
         cut = candidate.find('_', cut + 1)) {
      const size_t distance = edit_distance(key, candidate.substr(0, cut));
      if (distance < best_distance) {
        best_distance = distance;
        best = candidate;
      }
    }
  if (!best.empty()) return best;
  // A key in the wrong section: same last segment elsewhere.
  for (const auto& candidate : candidates)
    if (last_segment(candidate) == last_segment(key)) return candidate;
  return "";
}

std::vector<KeyInfo> list_keys(const Describe& describe) {
  std::vector<KeyInfo> keys;
  KeyLister lister(keys);
  describe(lister);
  return keys;
}

void load(const Describe& describe, const Sources& sources) {
  YAML::Node tree(YAML::NodeType::Map);
  for (const auto& file : sources.files) merge_into(tree, read_yaml_file(file), file);
  for (const auto& assignment : sources.overrides) apply_override(tree, assignment);
  load_tree(describe, tree);
}

void load_yaml_text(const Describe& describe, const std::string& yaml_text,
                    const std::vector<std::string>& overrides) {
  YAML::Node tree = parse_yaml(yaml_text, "config text");
  for (const auto& assignment : overrides) apply_override(tree, assignment);
  load_tree(describe, tree);
}

std::string dump(const Describe& describe, bool with_comments) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  Dumper dumper(out, with_comments);
  describe(dumper);
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

}  // namespace qwm::config
