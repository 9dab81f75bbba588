// The five LIBERO-90 pixel tasks on three scenes (docs/envs.md "Pixel tasks"). Names, instructions,
// goals and initial regions are LIBERO's (its bddl files); the objects are primitives
// (envs/tasks/libero_objects.h). "Left" is as the agentview camera sees it (world -y).
#include "envs/tasks/tasks.h"

#include "envs/pixel_tasks.h"
#include "envs/robot.h"
#include "envs/tasks/libero_objects.h"
#include "envs/tasks/libero_task.h"
#include "envs/tasks/task_common.h"

#include <fmt/format.h>

#include <functional>

namespace qwm::envs::tasks {
namespace {

constexpr Rgba kBlack = {0.07, 0.07, 0.08, 1};
constexpr double kDrawerStartsOpen = 0.15;   // LIBERO's (Open ?drawer) init: fully pulled out
constexpr double kDrawerClosedBelow = 0.01;  // Close: within 1 cm of shut
constexpr double kDrawerOpenAbove = 0.10;    // Open

// A free object of a scene: its MJCF, where it starts and how it may be turned.
struct Prop {
  std::string name;
  std::string xml;
  Region region;
  double yaw_low = 0, yaw_high = 0;
};

struct SceneSpec {
  std::string task, table_rgba;
  std::vector<Prop> props;
  std::string fixture_xml, fixture_contacts;  // the static cabinet (kitchen scenes)
};

std::string scene_model_xml(const SceneSpec& spec) {
  std::string world = libero_table_xml(spec.table_rgba) + spec.fixture_xml;
  for (const auto& prop : spec.props) {
    // Each prop starts at its region's centre, so that no two overlap before the first reset.
    world += with_position(prop.xml, (prop.region.x0 + prop.region.x1) / 2, (prop.region.y0 + prop.region.y1) / 2,
                           kLiberoTableTop + 0.0005);
  }
  const std::string contacts =
      spec.fixture_contacts.empty() ? "" : "  <contact>\n" + spec.fixture_contacts + "  </contact>\n";
  // Higher and further back than robosuite's agentview, as LIBERO's: the whole table is in view.
  const std::string agentview =
      R"(<camera name="agentview" pos="0.78 0 1.58" xyaxes="0 1 0 -0.66 0 0.751" fovy="50"/>)";
  return scene_xml("qwm_" + spec.task, {-0.56, 0.0, 0.912}, "", world, contacts, agentview);
}

// A pixel task: props placed in their regions, a goal predicate over the scene.
class LiberoScene : public LiberoTask {
 public:
  explicit LiberoScene(const SceneSpec& spec, const EnvOptions& options)
      : LiberoTask(spec.task, scene_model_xml(spec), pixel_task_info(spec.task).instruction, options),
        props_(spec.props) {
    for (const auto& prop : props_) bodies_.push_back(free_body(prop.name));
  }

 protected:
  void place_objects(std::mt19937_64& rng, bool randomize) override {
    for (size_t i = 0; i < props_.size(); ++i) {
      const auto xy = place_in(rng, props_[i].region, randomize);
      const double yaw = randomize ? uniform(rng, props_[i].yaw_low, props_[i].yaw_high)
                                   : (props_[i].yaw_low + props_[i].yaw_high) / 2;
      rest_on_table(bodies_[i], xy, yaw);
    }
  }

  int body_of(const std::string& prop) const { return require_id(model(), mjOBJ_BODY, prop); }

 private:
  std::vector<Prop> props_;
  std::vector<FreeBody> bodies_;
};

// The kitchen scenes: a cabinet whose top drawer starts open.
class KitchenTask final : public LiberoScene {
 public:
  enum class Goal { BowlInDrawer, CloseDrawer };

  KitchenTask(const SceneSpec& spec, const std::string& cabinet, Region cabinet_region, Goal goal,
              const EnvOptions& options)
      : LiberoScene(spec, options), cabinet_region_(cabinet_region), goal_(goal) {
    cabinet_body_ = body_of(cabinet);
    drawer_joint_ = require_id(model(), mjOBJ_JOINT, cabinet + "_top_drawer_joint");
    drawer_ = {body_of(cabinet + "_top_drawer"), kDrawerInsideLow, kDrawerInsideHigh};
    bowl_ = body_of("akita_black_bowl_1");
    // The cabinet is a fixture placed per episode: this env keeps its own copy of the model.
    model_ = make_model_private();
  }

 protected:
  void place_objects(std::mt19937_64& rng, bool randomize) override {
    const auto xy = place_in(rng, cabinet_region_, randomize);
    model_->body_pos[3 * cabinet_body_] = xy[0];
    model_->body_pos[3 * cabinet_body_ + 1] = xy[1];
    model_->body_pos[3 * cabinet_body_ + 2] = kLiberoTableTop;
    set_qpos_of(drawer_joint_, kDrawerStartsOpen);
    LiberoScene::place_objects(rng, randomize);
  }

  bool check_success() const override {
    if (goal_ == Goal::CloseDrawer) return qpos_of(drawer_joint_) < kDrawerClosedBelow;
    return in(bowl_, drawer_);
  }
  std::vector<double> model_parameters() const override {
    return {model_->body_pos[3 * cabinet_body_], model_->body_pos[3 * cabinet_body_ + 1]};
  }
  void set_model_parameters(const std::vector<double>& parameters) override {
    model_->body_pos[3 * cabinet_body_] = parameters.at(0);
    model_->body_pos[3 * cabinet_body_ + 1] = parameters.at(1);
  }

 private:
  Region cabinet_region_;
  Goal goal_;
  mjModel* model_ = nullptr;
  int cabinet_body_ = -1, drawer_joint_ = -1, bowl_ = -1;
  Container drawer_;
};

// In(object, container) scenes without fixtures.
class PlaceTask final : public LiberoScene {
 public:
  PlaceTask(const SceneSpec& spec, const std::string& object, const std::string& container,
            std::array<double, 3> low, std::array<double, 3> high, const EnvOptions& options)
      : LiberoScene(spec, options) {
    object_ = body_of(object);
    container_ = {body_of(container), low, high};
  }

 protected:
  bool check_success() const override { return in(object_, container_); }

 private:
  int object_ = -1;
  Container container_;
};

Prop butter(const std::string& name, Region region) {
  return {name, box_prop_xml(name, {0.035, 0.022, 0.014}, {0.95, 0.85, 0.4, 1}), region, 0, kPi};
}
Prop pudding(Region region) {
  return {"chocolate_pudding_1", box_prop_xml("chocolate_pudding_1", {0.03, 0.022, 0.045}, {0.4, 0.22, 0.1, 1}),
          region, 0, kPi};
}
Prop bowl(const std::string& name, Region region) { return {name, bowl_xml(name, kBlack), region, 0, 2 * kPi}; }

SceneSpec kitchen_scene10(const std::string& task) {
  SceneSpec spec{task, "0.55 0.38 0.22 1", {}, {}, {}};
  spec.props = {bowl("akita_black_bowl_1", {-0.125, -0.025, -0.075, 0.025}),
                butter("butter_1", {0.05, 0.12, 0.09, 0.16}),
                butter("butter_2", {-0.08, 0.2, -0.04, 0.24}),
                pudding({0.1, 0.25, 0.14, 0.29})};
  spec.fixture_xml = cabinet_xml("wooden_cabinet_1", {0.5, 0.33, 0.18, 1});
  spec.fixture_contacts = cabinet_contact_xml("wooden_cabinet_1");
  return spec;
}

SceneSpec kitchen_scene5(const std::string& task) {
  SceneSpec spec{task, "0.62 0.5 0.38 1", {}, {}, {}};
  spec.props = {bowl("akita_black_bowl_1", {0.005, -0.075, 0.055, -0.025}),
                {"plate_1", plate_xml("plate_1"), {-0.13, -0.25, -0.09, -0.21}},
                {"ketchup_1", box_prop_xml("ketchup_1", {0.02, 0.03, 0.06}, {0.8, 0.1, 0.08, 1}),
                 {0.1, -0.26, 0.14, -0.22}, 0, kPi}};
  spec.fixture_xml = cabinet_xml("white_cabinet_1", {0.92, 0.92, 0.9, 1});
  spec.fixture_contacts = cabinet_contact_xml("white_cabinet_1");
  return spec;
}

}  // namespace

std::unique_ptr<Env> make_libero_2(const EnvOptions& options) {
  return std::make_unique<KitchenTask>(kitchen_scene10("libero_2"), "wooden_cabinet_1",
                                       Region{-0.01, -0.31, 0.01, -0.29}, KitchenTask::Goal::BowlInDrawer,
                                       options);
}

std::unique_ptr<Env> make_libero_28(const EnvOptions& options) {
  return std::make_unique<KitchenTask>(kitchen_scene5("libero_28"),
                                       "white_cabinet_1", Region{-0.01, 0.29, 0.01, 0.31},
                                       KitchenTask::Goal::CloseDrawer, options);
}

std::unique_ptr<Env> make_libero_29(const EnvOptions& options) {
  return std::make_unique<KitchenTask>(kitchen_scene5("libero_29"), "white_cabinet_1",
                                       Region{-0.01, 0.29, 0.01, 0.31}, KitchenTask::Goal::BowlInDrawer,
                                       options);
}

std::unique_ptr<Env> make_libero_60(const EnvOptions& options) {
  SceneSpec spec{"libero_60", "0.45 0.3 0.2 1", {}, {}, {}};
  spec.props = {bowl("akita_black_bowl_1", {-0.125, -0.175, -0.075, -0.125}),
                bowl("akita_black_bowl_2", {-0.05, 0.0, -0.01, 0.04}),
                {"wooden_tray_1", tray_xml("wooden_tray_1"), {-0.01, 0.25, 0.01, 0.27}},
                {"salad_dressing_1", bottle_prop_xml("salad_dressing_1", 0.025, 0.065, {0.3, 0.55, 0.2, 1}),
                 {0.13, -0.14, 0.17, -0.1}},
                pudding({0.13, 0.04, 0.17, 0.08})};
  return std::make_unique<PlaceTask>(spec, "akita_black_bowl_1", "wooden_tray_1", kTrayInsideLow,
                                     kTrayInsideHigh, options);
}

std::unique_ptr<Env> make_libero_79(const EnvOptions& options) {
  SceneSpec spec{"libero_79", "0.6 0.5 0.38 1", {}, {}, {}};
  spec.props = {{"black_book_1", book_xml("black_book_1", {0.1, 0.1, 0.12, 1}), {-0.1, 0.06, -0.06, 0.1},
                 -kPi / 2, -kPi / 4},
                // Turned by pi: its "left" compartment (+y in its frame) is the camera's left.
                {"desk_caddy_1", caddy_xml("desk_caddy_1"), {0.07, -0.2, 0.09, -0.18}, kPi, kPi},
                {"red_coffee_mug_1", mug_xml("red_coffee_mug_1", {0.75, 0.12, 0.1, 1}), {0.1, 0.13, 0.14, 0.17}}};
  return std::make_unique<PlaceTask>(spec, "black_book_1", "desk_caddy_1", kCaddyLeftLow, kCaddyLeftHigh,
                                     options);
}

}  // namespace qwm::envs::tasks

namespace qwm::envs {

std::string PixelTaskInfo::env_name() const {
  std::string name = scene + "_" + instruction;
  for (char& c : name) if (c == ' ') c = '_';
  return name;
}

std::string PixelTaskInfo::bddl_content() const {
  return fmt::format("(define (problem {})\n  (:domain robosuite)\n  (:language {})\n  (:goal\n    (And {})\n  )\n)\n",
                     problem_name, instruction, goal);
}

}  // namespace qwm::envs
