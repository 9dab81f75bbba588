#include "envs/mujoco_util.h"

#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <map>
#include <mutex>
#include <stdexcept>

namespace qwm::envs {
namespace {

std::atomic<uint64_t> warning_count{0};
std::mutex last_warning_mutex;
std::string last_warning;

void throw_mujoco_error(const char* message) {
  throw MujocoError(fmt::format("MuJoCo error: {}", message));
}

const char* object_type_name(mjtObj type) {
  switch (type) {
    case mjOBJ_BODY: return "body";
    case mjOBJ_JOINT: return "joint";
    case mjOBJ_GEOM: return "geom";
    case mjOBJ_SITE: return "site";
    case mjOBJ_CAMERA: return "camera";
    case mjOBJ_ACTUATOR: return "actuator";
    default: return "object";
  }
}

}  // namespace

void record_mujoco_warning(const char* message) {
  warning_count.fetch_add(1);
  std::lock_guard<std::mutex> lock(last_warning_mutex);
  last_warning = message ? message : "";
}

void install_mujoco_handlers() {
  static std::once_flag once;
  std::call_once(once, [] {
    mju_user_error = throw_mujoco_error;
    mju_user_warning = record_mujoco_warning;
  });
}

uint64_t mujoco_warning_count() { return warning_count.load(); }

std::string last_mujoco_warning() {
  std::lock_guard<std::mutex> lock(last_warning_mutex);
  return last_warning;
}

void set_states_row(const mjModel* m, mjData* d, const double* row) {
  d->time = row[0];
  std::copy(row + 1, row + 1 + m->nq, d->qpos);
  std::copy(row + 1 + m->nq, row + 1 + m->nq + m->nv, d->qvel);
  mj_forward(m, d);
}

std::shared_ptr<const mjModel> compile_model(const std::string& xml) {
  install_mujoco_handlers();
  static std::mutex cache_mutex;
  static std::map<std::string, std::weak_ptr<const mjModel>> cache;
  std::lock_guard<std::mutex> lock(cache_mutex);
  if (auto it = cache.find(xml); it != cache.end()) {
    if (auto model = it->second.lock()) return model;
  }
  // MuJoCo 2.2 loads XML from files only; a VFS holds the string in memory.
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  const char* file_name = "qwm_scene.xml";
  if (mj_makeEmptyFileVFS(vfs.get(), file_name, static_cast<int>(xml.size())) != 0) {
    throw std::runtime_error("compile_model: could not allocate MuJoCo's virtual file system");
  }
  int index = mj_findFileVFS(vfs.get(), file_name);
  std::copy(xml.begin(), xml.end(), static_cast<char*>(vfs->filedata[index]));
  char error[1000] = "";
  mjModel* raw = mj_loadXML(file_name, vfs.get(), error, sizeof(error));
  mj_deleteVFS(vfs.get());
  if (!raw) {
    throw MujocoError(fmt::format("compile_model: MuJoCo rejected the scene XML: {}", error));
  }
  std::shared_ptr<const mjModel> model(raw, [](const mjModel* m) { mj_deleteModel(const_cast<mjModel*>(m)); });
  cache[xml] = model;
  return model;
}

bool bodies_in_contact(const mjModel* model, const mjData* data, int body_a, int body_b) {
  for (int i = 0; i < data->ncon; ++i) {
    const int b1 = model->geom_bodyid[data->contact[i].geom1], b2 = model->geom_bodyid[data->contact[i].geom2];
    if ((b1 == body_a && b2 == body_b) || (b1 == body_b && b2 == body_a)) return true;
  }
  return false;
}

int require_id(const mjModel* model, mjtObj type, const std::string& name) {
  int id = mj_name2id(model, type, name.c_str());
  if (id < 0) {
    throw std::invalid_argument(
        fmt::format("the MuJoCo model has no {} named '{}'", object_type_name(type), name));
  }
  return id;
}

}  // namespace qwm::envs
