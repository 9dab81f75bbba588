#pragma once
// The environment interface of the MuJoCo task suite (docs/envs.md).
// Torch-free on purpose: datasets, renderers, experts and the CLI build on this header alone;
// only envs/vec_env.h hands out torch tensors.
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

struct mjModel_;
struct mjData_;
typedef struct mjModel_ mjModel;
typedef struct mjData_ mjData;

namespace qwm::envs {

// An 8-bit image, HWC, row 0 = top of the picture.
struct Image {
  int height = 0, width = 0, channels = 3;
  std::vector<uint8_t> pixels;
};

struct Observation {
  // Spec order: robot0_eef_pos, robot0_eef_quat, robot0_gripper_qpos, object.
  std::vector<std::pair<std::string, std::vector<double>>> low_dim;
  // One entry per requested camera, keyed "<camera>_image" (e.g. "agentview_image"); the pixel
  // tasks use LIBERO's keys ("agentview_rgb", "eye_in_hand_rgb").
  std::vector<std::pair<std::string, Image>> images;
  // The language instruction of a pixel task (empty for the state tasks) and its token ids over
  // the fixed vocabulary of the pixel tasks' instructions (envs/tasks/libero_language.h).
  std::string instruction;
  std::vector<int64_t> instruction_tokens;

  // Throws std::invalid_argument naming the key and the valid keys.
  const std::vector<double>& at(const std::string& key) const;
  const Image& image(const std::string& key) const;
  bool has(const std::string& key) const;
  // Concatenation of low_dim in order: the policy input.
  std::vector<double> flat() const;
};

struct StepResult {
  Observation obs;
  double reward = 0;
  bool terminated = false;  // success ended the episode (a TD terminal)
  bool truncated = false;   // the horizon (or instability) ended it: not a TD terminal
  bool success = false;
  bool unstable = false;    // the simulator went unstable; the episode is over, reset before stepping
};

struct ArraySpec {
  std::string key;
  std::vector<int64_t> shape;  // low-dim: {n}; images: {height, width, 3}
  bool is_image = false;
};

struct EnvOptions {
  int horizon = 0;                   // 0 = the task default
  std::vector<std::string> cameras;  // cameras rendered into every observation ("agentview", ...)
  int image_width = 128, image_height = 128;
  bool reset_noise = true;           // joint noise N(0, 0.02) and object placement randomisation
  // The task's staged reward (docs/envs.md "Dense reward"; dense_reward_tasks()) in place of the
  // sparse one; success then no longer ends the episode, which runs to its horizon.
  bool dense_reward = false;
};

// One episode at a time; not thread-safe: one Env per thread.
class Env {
 public:
  virtual ~Env() = default;

  virtual const std::string& name() const = 0;
  virtual Observation reset(uint64_t seed) = 0;
  // 7-D action, clipped to [-1, 1]: dpos (x0.05 m), axis-angle drot (x0.5 rad), gripper (+1 closes).
  // One call = 1/20 s of simulation (25 physics substeps). Throws if the episode is over.
  virtual StepResult step(const std::vector<double>& action) = 0;
  virtual std::vector<ArraySpec> observation_spec() const = 0;
  virtual int action_dim() const = 0;
  virtual int horizon() const = 0;
  virtual int steps_taken() const = 0;
  virtual bool success() const = 0;
  virtual Observation observe() = 0;  // the current observation, without stepping
  // The cameras a pixel task is observed through (LIBERO: agentview, robot0_eye_in_hand); empty
  // for the state tasks. Request them in EnvOptions::cameras to get them in every observation.
  virtual std::vector<std::string> pixel_cameras() const { return {}; }
  // The language instruction of the task ("" for the state tasks).
  virtual std::string instruction() const { return {}; }

  // Renders a camera of the scene ("agentview", "robot0_eye_in_hand").
  // Throws std::runtime_error if no offscreen renderer is available.
  virtual Image render(const std::string& camera, int width, int height) = 0;

  // Flattened MuJoCo state as robomimic stores it in "states": [time, qpos..., qvel...].
  virtual std::vector<double> get_state() const = 0;
  // Restores a state from get_state() (and runs mj_forward; qpos stays as given, bit for bit).
  // Throws on a size mismatch.
  virtual void set_state(const std::vector<double>& state) = 0;
  // What step() depends on beyond get_state(), which Robomimic's layout leaves out (TaskEnv: the
  // gripper's commanded state, the controller's nullspace pose, MuJoCo's solver warm start and the
  // task's per-episode model changes: Lift's cube size, a kitchen scene's cabinet). set_state(s)
  // then set_hidden_state(h), s and h read from one env, makes the next step() the one that env
  // would take (the simulator world model, docs/search.md "Bounds"). Empty (the default) for an
  // env that has none.
  virtual std::vector<double> get_hidden_state() const { return {}; }
  // Call after set_state. Throws std::invalid_argument on a size mismatch or a non-finite value.
  virtual void set_hidden_state(const std::vector<double>& hidden);
  // The MJCF of the whole scene, for the HDF5 model_file attribute.
  virtual std::string model_xml() const = 0;
  // Number of episodes ended by simulator instability since construction.
  virtual int instability_count() const = 0;

  // Raw MuJoCo access for the renderer and the scripted experts.
  virtual const mjModel* model() const = 0;
  virtual mjData* data() = 0;
  virtual const mjData* data() const = 0;

  // Named poses in the world frame (throw naming the body/site if it does not exist).
  std::array<double, 3> body_pos(const std::string& body) const;
  std::array<double, 4> body_quat(const std::string& body) const;  // w x y z (MuJoCo order)
  std::array<double, 9> body_xmat(const std::string& body) const;  // row-major rotation
  std::array<double, 3> site_pos(const std::string& site) const;
  std::array<double, 9> site_xmat(const std::string& site) const;
};

// The functions below read the task registry (envs/task_registry.h: one row per task).
// Unknown name -> std::invalid_argument listing the valid names.
std::unique_ptr<Env> make_env(const std::string& name, const EnvOptions& options = {});
// Every registered task, in the registry's order.
std::vector<std::string> env_names();
// Robosuite's environment name of a state task ("PickPlaceCan" for can), what Robomimic's files
// record as env_args.env_name; a pixel task's is LIBERO's env name; other names come back as they are.
std::string robosuite_name(const std::string& task);
// The task a file's env_args.env_name names (robosuite_name's inverse); "" when none does.
std::string task_of_env_name(const std::string& env_name);
// The tasks that define a dense reward (EnvOptions::dense_reward).
std::vector<std::string> dense_reward_tasks();
// The dense reward of `task` on reaching each MuJoCo state of its scene `model_xml` (`count` rows
// of `width` values: time, qpos, qvel, as Robomimic's `states`), what step() returns on arriving
// there: for relabelling recorded demos. Throws std::invalid_argument for a task without one or
// rows of the wrong width, MujocoError for a scene that does not compile.
std::vector<double> dense_rewards_of_states(const std::string& task, const std::string& model_xml,
                                            const double* states, std::size_t count, std::size_t width);

}  // namespace qwm::envs
