#pragma once
// Strict JSON reading for the options structs: unknown keys and wrong types are errors that name
// the struct and the field; missing keys keep their defaults.
#include <nlohmann/json.hpp>

#include <initializer_list>
#include <stdexcept>
#include <string>

namespace qwm::models::detail {

inline void check_known_keys(const nlohmann::json& json, std::initializer_list<const char*> keys,
                             const std::string& what) {
  if (!json.is_object())
    throw std::invalid_argument(what + ": expected a JSON object, got " + json.type_name());
  for (const auto& item : json.items()) {
    bool known = false;
    for (const char* key : keys) known = known || item.key() == key;
    if (!known) {
      std::string list;
      for (const char* key : keys) list += (list.empty() ? "" : ", ") + std::string(key);
      throw std::invalid_argument(what + ": unknown option '" + item.key() + "' (known: " + list +
                                  ")");
    }
  }
}

template <class T>
void read_key(const nlohmann::json& json, const char* key, T& value, const std::string& what) {
  const auto it = json.find(key);
  if (it == json.end()) return;
  try {
    it->get_to(value);
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(what + "." + key + ": wrong type (" + it->dump() + "): " + e.what());
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(what + "." + key + ": " + e.what());
  }
}

}  // namespace qwm::models::detail
