#pragma once
// LiberoTask: what the five pixel tasks share (docs/envs.md "Pixel tasks"): LIBERO's observation
// keys, the language instruction, the two cameras, a 600-step horizon, placements drawn inside
// LIBERO's initial regions, and LIBERO's goal predicates In / Open / Close.
#include "envs/pixel_tasks.h"
#include "envs/task_env.h"

#include <array>
#include <random>
#include <string>
#include <vector>

namespace qwm::envs::tasks {

inline constexpr double kLiberoTableTop = 0.8;
inline constexpr int kLiberoHorizon = 600;

// An initial region as LIBERO's bddl files give it: (x0, y0, x1, y1) in metres on the table,
// relative to its centre (the world origin here).
struct Region {
  double x0, y0, x1, y1;
};

// A containment box of a body (the inside of a drawer, a tray, a compartment), in its frame.
struct Container {
  int body = -1;
  std::array<double, 3> low{}, high{};
};

// The table of the pixel scenes: 0.8 x 1.0 m, top at kLiberoTableTop.
std::string libero_table_xml(const std::string& rgba);

class LiberoTask : public TaskEnv {
 public:
  LiberoTask(std::string name, const std::string& xml, std::string instruction, const EnvOptions& options);

  std::vector<std::string> pixel_cameras() const override { return pixel_task_cameras(); }
  std::string instruction() const override { return instruction_; }
  Observation observe() override;
  // ee_pos 3, ee_ori 3 (axis-angle), ee_states 6 (= ee_pos, ee_ori), gripper_states 2, joint_states 7.
  std::vector<std::pair<std::string, int>> low_dim_layout() const override;
  void flat_observation(double* out) const override;

  // LIBERO's In(a, b): b touches a and a's position is inside b's containment box.
  bool in(int object_body, const Container& container) const;
  bool inside(int object_body, const Container& container) const;

 protected:
  int object_dim() const override { return 0; }
  void object_observation(double*) const override {}
  // agentview -> agentview_rgb, robot0_eye_in_hand -> eye_in_hand_rgb (LIBERO's file keys).
  std::string image_key(const std::string& camera) const override;

  // A point drawn uniformly in the region (its centre when not randomised).
  static std::array<double, 2> place_in(std::mt19937_64& rng, const Region& region, bool randomize);
  // A free body resting on the table at (x, y) with the given yaw.
  void rest_on_table(const FreeBody& body, const std::array<double, 2>& xy, double yaw);
  double qpos_of(int joint) const;
  void set_qpos_of(int joint, double value);

 private:
  std::string instruction_;
  std::vector<int64_t> tokens_;
};

}  // namespace qwm::envs::tasks
