#pragma once
// The pixel tasks (LIBERO-90) by name, with the facts a LIBERO file records about them, as the task
// registry holds them (envs/task_registry.h; docs/envs.md "Pixel tasks", docs/datasets.md "LIBERO layout").
#include <string>
#include <vector>

namespace qwm::envs {

struct PixelTaskInfo {
  std::string task;            // "libero_28"
  int libero_index = 0;        // position in LIBERO-90 (libero_suite_task_map.py)
  std::string scene;           // "KITCHEN_SCENE5"
  std::string problem_name;    // "libero_kitchen_tabletop_manipulation"
  std::string instruction;     // "close the top drawer of the cabinet"
  std::string goal;            // LIBERO's goal predicate, "(Close white_cabinet_1_top_region)"
  // LIBERO's bddl file name and env name: scene + "_" + the instruction's words joined by "_".
  std::string env_name() const;
  std::string bddl_file_name() const { return env_name() + ".bddl"; }
  // A BDDL problem of the task's language and goal (the objects are ours, not LIBERO's meshes).
  std::string bddl_content() const;
};

const std::vector<PixelTaskInfo>& pixel_tasks();
// The cameras every pixel task is observed through: agentview, robot0_eye_in_hand.
const std::vector<std::string>& pixel_task_cameras();
bool is_pixel_task(const std::string& task);
// Throws std::invalid_argument listing the pixel tasks.
const PixelTaskInfo& pixel_task_info(const std::string& task);

}  // namespace qwm::envs
