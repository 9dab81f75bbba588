#include "envs/task_env.h"

#include "envs/render/offscreen_renderer.h"
#include "envs/robot.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace qwm::envs {
namespace {

constexpr int kSubsteps = 25;  // 0.002 s physics, 20 Hz control

void write_quat_xyzw(const double* wxyz, double* out) {
  out[0] = wxyz[1];
  out[1] = wxyz[2];
  out[2] = wxyz[3];
  out[3] = wxyz[0];
}

}  // namespace

TaskEnv::TaskEnv(std::string name, const std::string& xml, int default_horizon,
                 const EnvOptions& options)
    : name_(std::move(name)), xml_(xml), options_(options) {
  if (options.horizon < 0) {
    throw std::invalid_argument(fmt::format("{}: horizon must be >= 0 (0 = task default {}), got {}",
                                            name_, default_horizon, options.horizon));
  }
  horizon_ = options.horizon > 0 ? options.horizon : default_horizon;
  model_ = compile_model(xml_);
  data_.reset(mj_makeData(model_.get()));
  if (!data_) throw std::runtime_error(fmt::format("{}: MuJoCo could not allocate mjData", name_));
  controller_.bind(model_.get());
  gripper_.bind(model_.get());
  for (int i = 0; i < 7; ++i) {
    arm_qpos_[i] = model_->jnt_qposadr[require_id(model_.get(), mjOBJ_JOINT, kArmJointNames[i])];
  }
  for (int i = 0; i < 2; ++i) {
    finger_qpos_[i] = model_->jnt_qposadr[require_id(model_.get(), mjOBJ_JOINT, kFingerJointNames[i])];
    finger_body_[i] = require_id(model_.get(), mjOBJ_BODY, kFingerBodies[i]);
  }
  hand_body_ = require_id(model_.get(), mjOBJ_BODY, kHandBody);
  grip_site_ = require_id(model_.get(), mjOBJ_SITE, kGripSite);
  for (const auto& camera : options_.cameras) require_id(model_.get(), mjOBJ_CAMERA, camera);
  if (!options_.cameras.empty() && (options_.image_width <= 0 || options_.image_height <= 0)) {
    throw std::invalid_argument(fmt::format("{}: image size must be positive, got {} x {}", name_,
                                            options_.image_width, options_.image_height));
  }
  saved_state_.resize(1 + model_->nq + model_->nv);
  mj_forward(model_.get(), data_.get());
}

TaskEnv::~TaskEnv() = default;

mjModel* TaskEnv::make_model_private() {
  mjModel* copy = mj_copyModel(nullptr, model_.get());
  if (!copy) throw std::runtime_error(fmt::format("{}: MuJoCo could not copy the model", name_));
  model_ = std::shared_ptr<const mjModel>(copy, [](const mjModel* m) { mj_deleteModel(const_cast<mjModel*>(m)); });
  controller_.bind(model_.get());
  gripper_.bind(model_.get());
  renderers_.clear();
  return copy;
}

Observation TaskEnv::reset(uint64_t seed) {
  const mjModel* m = model_.get();
  mjData* d = data_.get();
  mj_resetData(m, d);
  std::seed_seq seq{static_cast<uint32_t>(seed), static_cast<uint32_t>(seed >> 32), 0x51u};
  std::mt19937_64 rng(seq);
  std::normal_distribution<double> joint_noise(0.0, RobotLayout::kJointNoise);
  for (int i = 0; i < 7; ++i) {
    d->qpos[arm_qpos_[i]] = RobotLayout::kHomePose[i] + (options_.reset_noise ? joint_noise(rng) : 0.0);
  }
  d->qpos[finger_qpos_[0]] = RobotLayout::kFingerInitial;
  d->qpos[finger_qpos_[1]] = -RobotLayout::kFingerInitial;
  place_objects(rng, options_.reset_noise);
  mj_forward(m, d);
  controller_.set_nullspace_pose(d);
  gripper_.reset(0);
  steps_ = 0;
  episode_over_ = false;
  return observe();
}

bool TaskEnv::simulator_unstable() const {
  const mjData* d = data_.get();
  for (int w : {mjWARN_BADQPOS, mjWARN_BADQVEL, mjWARN_BADQACC, mjWARN_CONTACTFULL, mjWARN_CNSTRFULL,
                mjWARN_BADCTRL}) {
    if (d->warning[w].number > 0) return true;
  }
  for (int i = 0; i < model_->nq; ++i) if (!std::isfinite(d->qpos[i])) return true;
  for (int i = 0; i < model_->nv; ++i) if (!std::isfinite(d->qvel[i])) return true;
  return false;
}

void TaskEnv::restore_state(const std::vector<double>& state) {
  const mjModel* m = model_.get();
  mjData* d = data_.get();
  mj_resetData(m, d);  // also clears warnings and MuJoCo's scratch stack
  set_states_row(m, d, state.data());
}

StepResult TaskEnv::step(const std::vector<double>& action) {
  if (static_cast<int>(action.size()) != action_dim()) {
    throw std::invalid_argument(fmt::format("{}: step needs a {}-D action, got {} values", name_,
                                            action_dim(), action.size()));
  }
  for (double a : action) {
    if (!std::isfinite(a)) {
      throw std::invalid_argument(fmt::format("{}: the action contains NaN or inf; check the policy output", name_));
    }
  }
  if (episode_over_) {
    throw std::logic_error(fmt::format("{}: step after the episode ended; call reset(seed) first", name_));
  }
  std::array<double, 7> clipped;
  for (int i = 0; i < 7; ++i) clipped[i] = std::clamp(action[i], -1.0, 1.0);

  const mjModel* m = model_.get();
  mjData* d = data_.get();
  saved_state_[0] = d->time;
  std::copy(d->qpos, d->qpos + m->nq, saved_state_.begin() + 1);
  std::copy(d->qvel, d->qvel + m->nv, saved_state_.begin() + 1 + m->nq);

  bool unstable = false;
  try {
    for (int k = 0; k < kSubsteps && !unstable; ++k) {
      mj_step1(m, d);
      if (k == 0) controller_.set_goal(d, clipped.data());
      gripper_.substep(d, clipped[6]);
      controller_.apply_torques(d);
      mj_step2(m, d);
      unstable = simulator_unstable();
    }
  } catch (const MujocoError&) {
    unstable = true;  // MuJoCo gave up inside the step (our hook throws): end the episode
  }

  StepResult result;
  ++steps_;
  if (unstable) {
    ++instability_count_;
    restore_state(saved_state_);
    result.unstable = true;
    result.truncated = true;
    episode_over_ = true;
    result.obs = observe();
    return result;
  }
  mj_forward(m, d);  // kinematics and contacts of the new state, for observations and success
  result.success = check_success();
  // Sparse: success pays 1 and ends the episode (a TD terminal). Dense: the staged reward, and the
  // episode runs to its horizon, so holding the success keeps paying.
  result.reward = options_.dense_reward ? dense_reward() : result.success ? 1.0 : 0.0;
  result.terminated = result.success && !options_.dense_reward;
  result.truncated = !result.terminated && steps_ >= horizon_;
  episode_over_ = result.terminated || result.truncated;
  result.obs = observe();
  return result;
}

std::vector<std::pair<std::string, int>> TaskEnv::low_dim_layout() const {
  return {{"robot0_eef_pos", 3}, {"robot0_eef_quat", 4}, {"robot0_gripper_qpos", 2}, {"object", object_dim()}};
}

int TaskEnv::low_dim_size() const {
  int size = 0;
  for (const auto& entry : low_dim_layout()) size += entry.second;
  return size;
}

void TaskEnv::flat_observation(double* out) const {
  std::copy(grip_pos(), grip_pos() + 3, out);
  write_quat_xyzw(hand_quat(), out + 3);
  out[7] = finger_qpos(0);
  out[8] = finger_qpos(1);
  object_observation(out + 9);
}

Observation TaskEnv::observe() {
  std::vector<double> flat(low_dim_size());
  flat_observation(flat.data());
  Observation obs;
  const auto layout = low_dim_layout();
  obs.low_dim.reserve(layout.size());
  auto begin = flat.begin();
  for (const auto& [key, size] : layout) {
    obs.low_dim.emplace_back(key, std::vector<double>(begin, begin + size));
    begin += size;
  }
  for (const auto& camera : options_.cameras) {
    obs.images.emplace_back(image_key(camera), render(camera, options_.image_width, options_.image_height));
  }
  obs.instruction = instruction();
  return obs;
}

std::vector<ArraySpec> TaskEnv::observation_spec() const {
  std::vector<ArraySpec> spec;
  for (const auto& [key, size] : low_dim_layout()) spec.push_back({key, {size}, false});
  for (const auto& camera : options_.cameras) {
    spec.push_back({image_key(camera), {options_.image_height, options_.image_width, 3}, true});
  }
  return spec;
}

Image TaskEnv::render(const std::string& camera, int width, int height) {
  require_id(model_.get(), mjOBJ_CAMERA, camera);
  auto& renderer = renderers_[{width, height}];
  if (!renderer) renderer = std::make_unique<OffscreenRenderer>(model_.get(), width, height);
  return renderer->render(data_.get(), camera);
}

std::vector<double> TaskEnv::get_state() const {
  const mjModel* m = model_.get();
  const mjData* d = data_.get();
  std::vector<double> state(1 + m->nq + m->nv);
  state[0] = d->time;
  std::copy(d->qpos, d->qpos + m->nq, state.begin() + 1);
  std::copy(d->qvel, d->qvel + m->nv, state.begin() + 1 + m->nq);
  return state;
}

void TaskEnv::set_state(const std::vector<double>& state) {
  const size_t expected = 1 + model_->nq + model_->nv;
  if (state.size() != expected) {
    throw std::invalid_argument(fmt::format(
        "{}: set_state needs {} values (time, {} qpos, {} qvel), got {}; was the state recorded "
        "from another task?", name_, expected, model_->nq, model_->nv, state.size()));
  }
  for (double v : state) {
    if (!std::isfinite(v)) throw std::invalid_argument(fmt::format("{}: set_state got NaN or inf", name_));
  }
  restore_exactly(state);
}

void TaskEnv::restore_exactly(const std::vector<double>& state) {
  restore_state(state);
  // mj_forward normalises the free joints' quaternions in qpos, and not idempotently (by an ulp):
  // keep qpos as given, so that the next step is the one the env it was read from takes.
  std::copy(state.begin() + 1, state.begin() + 1 + model_->nq, data_->qpos);
}

std::vector<double> TaskEnv::get_hidden_state() const {
  const int nv = model_->nv;
  std::vector<double> hidden{gripper_.state()};
  const auto& q0 = controller_.nullspace_pose();
  hidden.insert(hidden.end(), q0.begin(), q0.end());
  hidden.insert(hidden.end(), data_->qacc_warmstart, data_->qacc_warmstart + nv);
  const auto parameters = model_parameters();
  hidden.insert(hidden.end(), parameters.begin(), parameters.end());
  return hidden;
}

void TaskEnv::set_hidden_state(const std::vector<double>& hidden) {
  const size_t nv = static_cast<size_t>(model_->nv), fixed = 1 + 7 + nv;
  const size_t expected = fixed + model_parameters().size();
  if (hidden.size() != expected) {
    throw std::invalid_argument(fmt::format(
        "{}: set_hidden_state needs {} values (gripper, 7 nullspace, {} warm start, {} model), got {}", name_,
        expected, nv, expected - fixed, hidden.size()));
  }
  for (double v : hidden) {
    if (!std::isfinite(v)) throw std::invalid_argument(fmt::format("{}: set_hidden_state got NaN or inf", name_));
  }
  if (expected > fixed) {
    const auto state = get_state();
    set_model_parameters({hidden.begin() + static_cast<std::ptrdiff_t>(fixed), hidden.end()});
    restore_exactly(state);
  }
  gripper_.reset(hidden[0]);
  std::array<double, 7> q0;
  std::copy(hidden.begin() + 1, hidden.begin() + 8, q0.begin());
  controller_.restore_nullspace_pose(q0);
  // After restore_state's mj_forward, which writes the warm start (qacc_warmstart = qacc).
  std::copy(hidden.begin() + 8, hidden.begin() + static_cast<std::ptrdiff_t>(fixed), data_->qacc_warmstart);
}

bool TaskEnv::bodies_touch(int body_a, int body_b) const {
  return bodies_in_contact(model_.get(), data_.get(), body_a, body_b);
}

bool TaskEnv::fingers_touch(int body) const {
  return bodies_touch(finger_body_[0], body) || bodies_touch(finger_body_[1], body);
}

TaskEnv::FreeBody TaskEnv::free_body(const std::string& body_name) const {
  int body = require_id(model_.get(), mjOBJ_BODY, body_name);
  int joint = model_->body_jntadr[body];
  if (joint < 0 || model_->jnt_type[joint] != mjJNT_FREE) {
    throw std::logic_error(fmt::format("{}: body '{}' has no free joint", name_, body_name));
  }
  return {body, model_->jnt_qposadr[joint], model_->jnt_dofadr[joint]};
}

void TaskEnv::set_free_pose(const FreeBody& body, const std::array<double, 3>& pos,
                            const std::array<double, 4>& quat) {
  double* q = data_->qpos + body.qpos_adr;
  std::copy(pos.begin(), pos.end(), q);
  std::copy(quat.begin(), quat.end(), q + 3);
  std::fill(data_->qvel + body.dof_adr, data_->qvel + body.dof_adr + 6, 0.0);
}

void TaskEnv::pose_features(int body, double* out) const {
  const mjData* d = data_.get();
  const double* pos = d->xpos + 3 * body;
  const double* quat = d->xquat + 4 * body;
  std::copy(pos, pos + 3, out);
  write_quat_xyzw(quat, out + 3);
  double offset[3] = {pos[0] - grip_pos()[0], pos[1] - grip_pos()[1], pos[2] - grip_pos()[2]};
  mju_mulMatTVec(out + 7, d->xmat + 9 * hand_body_, offset, 3, 3);
  double eef_inverse[4], relative[4];
  mju_negQuat(eef_inverse, d->xquat + 4 * hand_body_);
  mju_mulQuat(relative, eef_inverse, quat);
  write_quat_xyzw(relative, out + 10);
}

}  // namespace qwm::envs
