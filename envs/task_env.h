#pragma once
// TaskEnv: the shared machinery of every table-top task (robot, OSC controller, gripper, seeded
// reset, instability handling, observations). A task adds its MJCF and a small class with the
// reset distribution, the success test and the object observation (the mujoco_mpc pattern).
#include "envs/env.h"
#include "envs/mujoco_util.h"
#include "envs/osc_controller.h"

#include <array>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

namespace qwm::envs {

class OffscreenRenderer;

class TaskEnv : public Env {
 public:
  TaskEnv(std::string name, const std::string& xml, int default_horizon, const EnvOptions& options);
  ~TaskEnv() override;

  const std::string& name() const override { return name_; }
  Observation reset(uint64_t seed) override;
  StepResult step(const std::vector<double>& action) override;
  std::vector<ArraySpec> observation_spec() const override;
  int action_dim() const override { return 7; }
  int horizon() const override { return horizon_; }
  int steps_taken() const override { return steps_; }
  bool success() const override { return check_success(); }
  Observation observe() override;
  Image render(const std::string& camera, int width, int height) override;
  std::vector<double> get_state() const override;
  void set_state(const std::vector<double>& state) override;
  // [gripper state, nullspace pose (7), qacc_warmstart (nv), model_parameters()...]
  std::vector<double> get_hidden_state() const override;
  void set_hidden_state(const std::vector<double>& hidden) override;
  std::string model_xml() const override { return xml_; }
  // (tasks whose model changes per episode override model_xml)
  int instability_count() const override { return instability_count_; }
  const mjModel* model() const override { return model_.get(); }
  mjData* data() override { return data_.get(); }
  const mjData* data() const override { return data_.get(); }

  // The low-dim observation keys and sizes, in order (Robomimic's for the state tasks).
  virtual std::vector<std::pair<std::string, int>> low_dim_layout() const;
  // Size of the policy input (sum of the low-dim observation sizes).
  int low_dim_size() const;
  // Writes the flat low-dim observation (the policy input) without building an Observation.
  virtual void flat_observation(double* out) const;
  bool episode_over() const { return episode_over_; }
  double gripper_state() const { return gripper_.state(); }
  const OscController& controller() const { return controller_; }
  // True if either finger (pads included) touches `body`.
  bool fingers_touch(int body) const;
  bool bodies_touch(int body_a, int body_b) const;

 protected:
  // Places the task's objects into data()->qpos (robot already at its reset pose).
  virtual void place_objects(std::mt19937_64& rng, bool randomize) = 0;
  virtual bool check_success() const = 0;
  // The reward under EnvOptions::dense_reward, in the state just reached (make_env admits the
  // option only for the tasks of dense_reward_tasks(), which override this).
  virtual double dense_reward() const { throw std::logic_error(name_ + ": no dense reward"); }
  // What place_objects changed in the model this episode (Lift: the cube's half size), as part of
  // the hidden state; set_model_parameters may lose the MuJoCo state (set_hidden_state restores it).
  virtual std::vector<double> model_parameters() const { return {}; }
  virtual void set_model_parameters(const std::vector<double>& parameters) { (void)parameters; }
  virtual int object_dim() const = 0;
  virtual void object_observation(double* out) const = 0;  // object_dim() values
  // The observation key of a camera's image ("<camera>_image" as Robomimic names it).
  virtual std::string image_key(const std::string& camera) const { return camera + "_image"; }

  struct FreeBody {
    int body = -1, qpos_adr = -1, dof_adr = -1;
  };
  // A body whose first joint is a free joint; throws if the model has none.
  FreeBody free_body(const std::string& body_name) const;
  // quat is w x y z.
  void set_free_pose(const FreeBody& body, const std::array<double, 3>& pos,
                     const std::array<double, 4>& quat);
  // Pose features of a body as robosuite computes them: pos 3, quat 4 (x y z w), pos in the
  // end-effector frame 3, quat in the end-effector frame 4 (x y z w) = 14 values.
  void pose_features(int body, double* out) const;
  const double* grip_pos() const { return data_->site_xpos + 3 * grip_site_; }
  const double* hand_quat() const { return data_->xquat + 4 * hand_body_; }  // w x y z
  double arm_qpos(int joint) const { return data_->qpos[arm_qpos_[joint]]; }
  double finger_qpos(int finger) const { return data_->qpos[finger_qpos_[finger]]; }
  // Gives this env its own copy of the model (for tasks that resize objects per episode);
  // the caller must call mj_setConst after editing it.
  mjModel* make_model_private();

  int hand_body_ = -1, grip_site_ = -1;

 private:
  bool simulator_unstable() const;
  void restore_state(const std::vector<double>& state);
  void restore_exactly(const std::vector<double>& state);  // restore_state, qpos bit for bit

  std::string name_, xml_;
  EnvOptions options_;
  int horizon_ = 0;
  std::shared_ptr<const mjModel> model_;
  DataPtr data_;
  OscController controller_;
  GripperStateMachine gripper_;
  std::array<int, 7> arm_qpos_{};
  std::array<int, 2> finger_qpos_{};
  std::array<int, 2> finger_body_{};
  int steps_ = 0;
  bool episode_over_ = true;
  int instability_count_ = 0;
  std::vector<double> saved_state_;
  std::map<std::pair<int, int>, std::unique_ptr<OffscreenRenderer>> renderers_;  // by (width, height)
};

}  // namespace qwm::envs
