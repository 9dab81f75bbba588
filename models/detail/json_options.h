#pragma once
// Strict JSON reading for the options structs: unknown keys and wrong types are errors that name
// the struct and the field; missing keys keep their defaults.
#include <nlohmann/json.hpp>

#include <initializer_list>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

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
struct is_integer_list : std::false_type {};
template <class E>
struct is_integer_list<std::vector<E>> : std::is_integral<E> {};

// nlohmann converts a JSON float to an integer type without a range check (undefined behaviour
// for 1e54, found by fuzz_checkpoint): integer fields take JSON integers only.
template <class T>
void require_integers(const nlohmann::json& json, const std::string& where) {
  auto check = [&](const nlohmann::json& j) {
    if (!j.is_number_integer()) throw std::invalid_argument(where + ": expected an integer, got " + j.dump());
  };
  if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) check(json);
  if constexpr (is_integer_list<T>::value) {
    if (json.is_array())
      for (const auto& item : json) check(item);
  }
}

template <class T>
void read_key(const nlohmann::json& json, const char* key, T& value, const std::string& what) {
  const auto it = json.find(key);
  if (it == json.end()) return;
  require_integers<T>(*it, what + "." + key);
  try {
    it->get_to(value);
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument(what + "." + key + ": wrong type (" + it->dump() + "): " + e.what());
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(what + "." + key + ": " + e.what());
  }
}

}  // namespace qwm::models::detail
