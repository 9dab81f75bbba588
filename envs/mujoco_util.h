#pragma once
// MuJoCo plumbing shared by the tasks: error/warning hooks, model compilation from an XML
// string (through MuJoCo's VFS, nothing on disk), a cache that shares one immutable mjModel
// between all envs of a task, and name lookups that fail with a clear message.
#include <mujoco/mujoco.h>

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>

namespace qwm::envs {

// An error MuJoCo itself raised (through mju_error, or a scene it would not compile). A task's
// step() catches this type, and only this type, as a simulator instability: any other exception
// is a bug and propagates.
class MujocoError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Installs process-wide hooks (idempotent): MuJoCo errors become MujocoError (never exit()),
// warnings are counted and kept instead of being printed or logged to MUJOCO_LOG.TXT.
void install_mujoco_handlers();
// The library's own warning hook (what install_mujoco_handlers sets), for tests that swap hooks.
void record_mujoco_warning(const char* message);
uint64_t mujoco_warning_count();
std::string last_mujoco_warning();

struct DataDeleter {
  void operator()(mjData* data) const { mj_deleteData(data); }
};
using DataPtr = std::unique_ptr<mjData, DataDeleter>;

// Compiles an MJCF string; throws MujocoError with MuJoCo's message on failure.
// Identical XML returns the same shared model (it is never modified after compilation).
std::shared_ptr<const mjModel> compile_model(const std::string& xml);

// Sets one row of Robomimic's `states` (time, nq qpos, nv qvel; 1 + nq + nv values, checked by the
// caller) into `d` and runs mj_forward.
void set_states_row(const mjModel* m, mjData* d, const double* row);

// Object id by name; throws std::invalid_argument naming the object if it does not exist.
int require_id(const mjModel* model, mjtObj type, const std::string& name);
// True if a contact in `data` joins a geom of body_a with a geom of body_b.
bool bodies_in_contact(const mjModel* model, const mjData* data, int body_a, int body_b);

}  // namespace qwm::envs
