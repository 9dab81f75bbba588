#include "envs/env.h"

#include "envs/mujoco_util.h"

#include <fmt/format.h>

#include <stdexcept>

namespace qwm::envs {
namespace {

template <typename Entries>
std::string key_list(const Entries& entries) {
  std::string keys;
  for (const auto& [key, value] : entries) keys += (keys.empty() ? "" : ", ") + key;
  return keys;
}

}  // namespace

const std::vector<double>& Observation::at(const std::string& key) const {
  for (const auto& [name, values] : low_dim) {
    if (name == key) return values;
  }
  throw std::invalid_argument(fmt::format("observation has no low-dim key '{}'; valid keys: {}", key,
                                          key_list(low_dim)));
}

const Image& Observation::image(const std::string& key) const {
  for (const auto& [name, picture] : images) {
    if (name == key) return picture;
  }
  throw std::invalid_argument(fmt::format(
      "observation has no image '{}'; images: {} (request cameras in EnvOptions::cameras)", key,
      images.empty() ? std::string("none") : key_list(images)));
}

bool Observation::has(const std::string& key) const {
  for (const auto& entry : low_dim) if (entry.first == key) return true;
  for (const auto& entry : images) if (entry.first == key) return true;
  return false;
}

std::vector<double> Observation::flat() const {
  std::vector<double> out;
  for (const auto& entry : low_dim) out.insert(out.end(), entry.second.begin(), entry.second.end());
  return out;
}

void Env::set_hidden_state(const std::vector<double>& hidden) {
  if (!hidden.empty())
    throw std::invalid_argument(fmt::format("{}: set_hidden_state got {} values; this env has no hidden state",
                                            name(), hidden.size()));
}

std::array<double, 3> Env::body_pos(const std::string& body) const {
  int id = require_id(model(), mjOBJ_BODY, body);
  const double* p = data()->xpos + 3 * id;
  return {p[0], p[1], p[2]};
}

std::array<double, 4> Env::body_quat(const std::string& body) const {
  int id = require_id(model(), mjOBJ_BODY, body);
  const double* q = data()->xquat + 4 * id;
  return {q[0], q[1], q[2], q[3]};
}

std::array<double, 9> Env::body_xmat(const std::string& body) const {
  int id = require_id(model(), mjOBJ_BODY, body);
  std::array<double, 9> out;
  std::copy(data()->xmat + 9 * id, data()->xmat + 9 * id + 9, out.begin());
  return out;
}

std::array<double, 3> Env::site_pos(const std::string& site) const {
  int id = require_id(model(), mjOBJ_SITE, site);
  const double* p = data()->site_xpos + 3 * id;
  return {p[0], p[1], p[2]};
}

std::array<double, 9> Env::site_xmat(const std::string& site) const {
  int id = require_id(model(), mjOBJ_SITE, site);
  std::array<double, 9> out;
  std::copy(data()->site_xmat + 9 * id, data()->site_xmat + 9 * id + 9, out.begin());
  return out;
}

}  // namespace qwm::envs
