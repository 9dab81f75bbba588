#include "envs/experts/scene_lookup.h"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <stdexcept>

namespace qwm::envs::experts {
namespace {

int find_object(const Env& env, mjtObj type, int count, const std::vector<std::string>& names, const char* what) {
  const mjModel* m = env.model();
  if (!m) throw std::runtime_error("scripted expert: the env has no MuJoCo model");
  for (const auto& name : names) {
    const int id = mj_name2id(m, type, name.c_str());
    if (id >= 0) return id;
  }
  for (int i = 0; i < count && !names.empty(); ++i) {
    const char* name = mj_id2name(m, type, i);
    if (name && std::string(name).find(names.front()) != std::string::npos) return i;
  }
  std::string wanted;
  for (const auto& name : names) wanted += (wanted.empty() ? "" : " / ") + name;
  throw std::runtime_error(std::string("scripted expert: the '") + env.name() + "' scene has no " + what +
                           " named " + wanted + " (the task model and the expert disagree)");
}

}  // namespace

int find_body(const Env& env, const std::vector<std::string>& names) {
  return find_object(env, mjOBJ_BODY, env.model() ? env.model()->nbody : 0, names, "body");
}

int find_geom(const Env& env, const std::vector<std::string>& names) {
  return find_object(env, mjOBJ_GEOM, env.model() ? env.model()->ngeom : 0, names, "geom");
}

Pose body_pose(const Env& env, int body) {
  const mjData* d = env.data();
  Pose p;
  p.pos = {d->xpos[3 * body], d->xpos[3 * body + 1], d->xpos[3 * body + 2]};
  std::copy(d->xmat + 9 * body, d->xmat + 9 * body + 9, p.rot.begin());
  return p;
}

int first_geom(const Env& env, int body) {
  const mjModel* m = env.model();
  if (m->body_geomnum[body] < 1)
    throw std::runtime_error(std::string("scripted expert: body '") + mj_id2name(m, mjOBJ_BODY, body) +
                             "' has no geom");
  return m->body_geomadr[body];
}

Pose geom_pose(const Env& env, int geom) {
  const mjData* d = env.data();
  Pose p;
  p.pos = {d->geom_xpos[3 * geom], d->geom_xpos[3 * geom + 1], d->geom_xpos[3 * geom + 2]};
  std::copy(d->geom_xmat + 9 * geom, d->geom_xmat + 9 * geom + 9, p.rot.begin());
  return p;
}

Vec3 geom_size(const Env& env, int geom) {
  const mjModel* m = env.model();
  return {m->geom_size[3 * geom], m->geom_size[3 * geom + 1], m->geom_size[3 * geom + 2]};
}

}  // namespace qwm::envs::experts
