#pragma once
// The root config of a training run (`qwm train`, `qwm config show`): every knob of the learner,
// the replay, the networks, the world model and the search, bound to the typed config mechanism of
// qwm/config.h. The models' and search's option structs are bound field by field by free
// describe functions here, so models/ and search/ stay free of YAML.
//
//   qwm::RunConfig config;
//   qwm::config::load(qwm::config::describer(config), {{"configs/rlpd/lift.yaml"}, {"seed=3"}});
#include <cstdint>
#include <string>
#include <vector>

#include "models/critic_ensemble.h"
#include "models/dynamics_model.h"
#include "models/edit_policy.h"
#include "models/ezv2_model.h"
#include "models/flow_policy.h"
#include "models/gaussian_actor.h"
#include "models/mlp.h"
#include "models/tdmpc2_model.h"
#include "models/value_net.h"
#include "qwm/config.h"
#include "qwm/video_world_model_training.h"
#include "search/adapter_params.h"  // expo.proposal, search.critic
#include "search/gumbel_params.h"
#include "search/mppi_params.h"
#include "search/planner.h"  // PlannerKind
#include "search/tree_params.h"

namespace qwm {

// Where the world-model search chooses actions (docs/search.md "Where the search is used").
enum class SearchAt { None, Sample, Eval, Both };
SearchAt parse_search_at(const std::string& text);  // throws std::invalid_argument
std::string to_string(SearchAt at);
inline bool search_when_sampling(SearchAt at) { return at == SearchAt::Sample || at == SearchAt::Both; }
inline bool search_when_evaluating(SearchAt at) { return at == SearchAt::Eval || at == SearchAt::Both; }

// What steps the search's states (world_model.kind; docs/search.md "Bounds: identity and simulator
// world models"): the learned model of world_model.path, s' = s, or the task's own physics.
enum class WorldModelKind { Learned, Identity, Simulator };
WorldModelKind parse_world_model_kind(const std::string& text);  // throws std::invalid_argument
std::string to_string(WorldModelKind kind);

// Which agents a run keeps beside checkpoints/latest.pt (train.keep_checkpoints; docs/training.md
// "Kept checkpoints", qwm/run/kept_checkpoints.h): none, the best evaluation's (best.pt), every
// evaluation's (eval-<env_steps>.pt), or both.
enum class KeepCheckpoints { None, Best, EveryEval, Both };
KeepCheckpoints parse_keep_checkpoints(const std::string& text);  // throws std::invalid_argument
std::string to_string(KeepCheckpoints keep);
inline bool keeps_best(KeepCheckpoints keep) { return keep == KeepCheckpoints::Best || keep == KeepCheckpoints::Both; }
inline bool keeps_every_eval(KeepCheckpoints keep) {
  return keep == KeepCheckpoints::EveryEval || keep == KeepCheckpoints::Both;
}

struct ReplayConfig {
  std::string offline_data;         // Robomimic HDF5 of demonstrations ("" = none: online only)
  std::string filter_key;           // mask/<filter_key> of the HDF5 file ("" = every demo)
  std::vector<std::string> obs_keys{"robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos",
                                    "object"};  // concatenated in this order (the env's flat())
  int64_t capacity = 1'000'000;     // online ring buffer size
  double offline_ratio = 0.5;       // share of every batch drawn from the demonstrations
  void describe(config::FieldVisitor& v);
};

struct TrainConfig {
  int64_t start_steps = 5000;       // env steps before the first update
  int64_t utd = 20;                 // critic updates per env step
  int64_t batch = 256;
  double gamma = 0.99;
  double tau = 0.005;
  double lr = 3e-4;
  int64_t env_steps = 1'000'000;
  int64_t eval_every = 10'000;
  int64_t eval_episodes = 50;
  int64_t eval_parallel = 10;       // evaluation episodes stepped in lockstep (one batched act)
  bool eval_video = false;          // a frame grid of the first evaluation episode in tb/ (pixel tasks)
  int64_t num_envs = 1;             // training envs stepped in lockstep (one batched act per step)
  bool overlap = false;             // act with a copy of the agent while the learner updates
  int64_t actor_sync_every = 1;     // several processes: rounds between the learner's weight broadcasts
  int64_t checkpoint_every = 50'000;
  KeepCheckpoints keep_checkpoints = KeepCheckpoints::None;  // agents kept at evaluations (best.pt, eval-N.pt)
  int64_t log_every = 1000;
  bool backup_entropy = true;       // RLPD: -alpha log pi in the TD target (EXPO's scripts: off)
  double init_temperature = 1.0;
  double target_entropy_scale = 0.5;  // target entropy = -scale * |A|
  int64_t horizon = 0;              // episode length (0 = the task default)
  bool dense_reward = false;        // the task's staged reward; success no longer ends an episode
  bool progress = true;             // progress bar on stderr
  void describe(config::FieldVisitor& v);
};

struct ExpoConfig {
  int64_t otf_samples = 8;          // N base actions of the on-the-fly policy (8 + 8 edited candidates)
  double ema_rate = 0.001;          // EMA of the flow policy used for acting
  search::ExpoProposal proposal = search::ExpoProposal::Edited;  // what the search's sampler proposes
  search::CriticReduction act_critic;  // how acting ranks the OTF candidates (default: online mean)
  void describe(config::FieldVisitor& v);
};

// The model-free baselines on the same learner core (docs/training.md "Baselines").
struct IdqlConfig {
  int64_t samples = 32;             // flow samples ranked by min Q when acting (best-of-N)
  double expectile = 0.7;           // of V's regression on min-pair Q_target(s, a) (0.9: sparse, long tasks)
  void describe(config::FieldVisitor& v);
};

struct FqlConfig {
  double alpha = 10.0;              // weight of the distillation term |mu(s, z) - flow(s, z)|^2
  bool normalize_q = false;         // divide the Q term by mean |Q| (no gradient)
  models::MLPOptions policy;        // the one-step policy mu([s, z]) (dims come from the task)
  FqlConfig();
  void describe(config::FieldVisitor& v);
};

struct AwrConfig {
  double expectile = 0.9;           // of V's regression on r + gamma V'(s') (0.5: plain TD)
  double beta = 1.0;                // advantage temperature: weight = min(exp(A / beta), max_weight)
  double max_weight = 20.0;
  void describe(config::FieldVisitor& v);
};

struct DsrlConfig {
  double noise_scale = 1.5;         // the noise actor's tanh output times this is the flow's input noise
  void describe(config::FieldVisitor& v);
};

struct QsmConfig {
  double beta = 3.0;                // the score matches beta grad_a Q (QSM: 1, 3 or 10)
  double bc_weight = 10.0;          // weight of the BC term (QSM: 1, 10 or 30; qam's default 0 = none)
  void describe(config::FieldVisitor& v);
};

struct QamConfig {
  double beta = 0.3;                // inverse temperature: target policy ~ base(a|s) exp(beta Q(s, a))
  double grad_clip = 1.0;           // global gradient-norm clip of the policy updates (0: off)
  void describe(config::FieldVisitor& v);
};

// agent: tdmpc2 (docs/training.md "TD-MPC2"): its own latent model, losses and planner; TD-MPC2's
// defaults (nicklashansen/tdmpc2 config.yaml).
struct TdMpc2Config {
  models::TdMpc2ModelOptions model;  // dims come from the task
  int64_t horizon = 3;              // steps of each training window
  double rho = 0.5;                 // weight rho^t of window step t
  double consistency_coef = 20;
  double reward_coef = 0.1;
  double value_coef = 0.1;
  double entropy_coef = 1e-4;
  double encoder_lr_scale = 0.3;
  double grad_clip = 20;
  double tau = 0.01;                // target Q heads and the running Q scale
  bool padded_windows = false;      // windows may run past an episode's end, the padding masked
  bool plan = true;                 // act by MPPI (false: the prior alone)
  search::MppiParams mppi;
  void describe(config::FieldVisitor& v);
};

// agent: ezv2 (docs/training.md "EfficientZero V2"): its own latent model, losses and Gumbel
// search; EZ-V2's defaults for state inputs (ez/config/exp/dmc_state.yaml).
struct EzV2Config {
  EzV2Config() { gumbel.noise = false; }
  models::EzV2ModelOptions model;   // dims come from the task
  int64_t unroll = 5;               // K: dynamics steps of each training window
  double reward_coef = 1.0;
  double value_coef = 0.25;         // EZ-V2's 0.5 times the 0.5 inside its value loss
  double policy_coef = 1.0;
  double consistency_coef = 2.0;
  double entropy_coef = 0.05;
  double weight_decay = 2e-5;       // Adam's L2 term
  int64_t warmup = 1000;            // updates of linear learning-rate warm-up
  double grad_clip = 5;
  int64_t target_every = 200;       // updates between copies of the model into its target
  bool plan = true;                 // act by the Gumbel search (false: the policy head alone)
  search::GumbelParams gumbel;      // acting and reanalysis; its discount is train.gamma
  void describe(config::FieldVisitor& v);
};

struct WorldModelConfig {
  std::string path;                 // a DynamicsModel checkpoint from `qwm train-wm` ("" = none)
  WorldModelKind kind = WorldModelKind::Learned;  // identity / simulator: the diagnostic bounds
  models::DynamicsModelOptions model;  // architecture for `qwm train-wm` (dims come from the data)
  int64_t steps = 100'000;
  int64_t batch = 256;
  double lr = 3e-4;
  double validation_fraction = 0.1;  // share of demos held out
  int64_t eval_every = 5000;
  int64_t checkpoint_every = 5000;  // train-wm steps between training checkpoints (0: at the end)
  int64_t bucket_kb = 25600;        // several processes: gradient bucket size (DDP's 25 MB; qwm/gradient_buckets.h)
  void describe(config::FieldVisitor& v);
};

struct SearchConfig {
  search::SearchParams params;
  SearchAt at = SearchAt::None;
  search::CriticReduction critic;   // how the ensemble scores search nodes (default: mean)
  double budget_ms = 0;             // > 0: each decision fits this many ms (N, then K and N_leaf, then D, shrink)
  search::PlannerKind planner = search::PlannerKind::Tree;
  search::MppiParams mppi;          // planner = mppi
  search::GumbelParams gumbel;      // planner = gumbel
  void describe(config::FieldVisitor& v);
};

// Pixel tasks (libero_<i>): what the agent sees and the encoder in front of it (docs/training.md
// "From pixels"). The encoder's architecture is models::PixelEncoderOptions.
struct PixelConfig {
  int64_t image_size = 128;         // camera H = W rendered by the env and stored in replay
  std::vector<std::string> cameras{"agentview_rgb", "eye_in_hand_rgb"};
  std::vector<std::string> proprio_keys{"ee_pos", "ee_ori", "gripper_states", "joint_states"};
  bool instruction = true;          // feed the instruction's token embedding to the agent
  int64_t instruction_dim = 16;
  int64_t frame_stack = 1;
  int64_t conv_channels = 32;
  int64_t conv_layers = 4;
  int64_t feature_dim = 50;         // per camera
  int64_t shift_pad = 4;            // random-shift augmentation in updates (0: off)
  void describe(config::FieldVisitor& v);
};

// The video world model of the pixel tasks (`qwm train-vwm`; docs/models.md "Video world
// model"). Its cameras and image size are pixel.cameras and pixel.image_size; its proprioception,
// action and vocabulary sizes come from the data.
struct VideoWorldModelConfig {
  std::string path;                      // a VideoWorldModel checkpoint from `qwm train-vwm` ("" = none)
  VideoWorldModelTrainingOptions training;
  int64_t picture_samples = 3;           // K predictions per row of predictions.png
  void describe(config::FieldVisitor& v);
};

// Mixed precision (docs/performance.md, "bfloat16 critic update"): float32, or bfloat16 for the
// critic ensemble's matrix multiplies (its update, its TD-target and search forwards) with float32
// accumulation, master weights, Adam state, LayerNorm, losses and Polyak. CPU only (oneDNN).
// The pixel networks take the same dtype, and channels_last (docs/performance.md, "Pixel networks:
// channels-last and bfloat16").
struct ComputeConfig {
  c10::ScalarType dtype = c10::ScalarType::Float;  // kFloat32 | kBFloat16
  bool channels_last = true;                       // the pixel encoder and autoencoders in NHWC
  void describe(config::FieldVisitor& v);
  models::ConvCompute conv() const { return {dtype, channels_last}; }
};

struct RunConfig {
  std::string name;                 // runs/<name>/ ("" = <agent>-<task>-s<seed>)
  std::string task = "lift";
  std::string agent = "rlpd";       // one of agent_kinds()
  int64_t seed = 0;
  std::string device = "cpu";       // cpu | cuda
  int64_t threads = 0;              // LibTorch threads (0 = keep the program's --threads)
  std::string runs_dir = "runs";
  ReplayConfig replay;
  TrainConfig train;
  models::CriticEnsembleOptions critic;
  models::GaussianActorOptions actor;
  models::FlowPolicyOptions flow;
  models::EditPolicyOptions edit;
  ExpoConfig expo;
  models::ValueNetOptions value;    // V(s) of idql and awr
  IdqlConfig idql;
  FqlConfig fql;
  AwrConfig awr;
  DsrlConfig dsrl;
  QsmConfig qsm;
  QamConfig qam;
  TdMpc2Config tdmpc2;
  EzV2Config ezv2;
  WorldModelConfig world_model;
  SearchConfig search;
  PixelConfig pixel;
  VideoWorldModelConfig video_world_model;
  ComputeConfig compute;

  RunConfig();
  void describe(config::FieldVisitor& v);
  std::string run_name() const;     // name, or the default built from agent, task and seed
};

// Field bindings of the option structs (state_dim / action_dim are not config: they come from
// the env or the data).
void describe(config::FieldVisitor& v, models::CriticEnsembleOptions& options);
void describe(config::FieldVisitor& v, models::GaussianActorOptions& options);
void describe(config::FieldVisitor& v, models::FlowPolicyOptions& options);
void describe(config::FieldVisitor& v, models::EditPolicyOptions& options);
void describe(config::FieldVisitor& v, models::ValueNetOptions& options);
void describe(config::FieldVisitor& v, models::DynamicsModelOptions& options);
void describe(config::FieldVisitor& v, models::VideoWorldModelOptions& options);
void describe(config::FieldVisitor& v, search::SearchParams& params);
// samples_may_match_tree: samples = 0 means "match the tree search" (search.mppi; not tdmpc2.mppi).
void describe(config::FieldVisitor& v, search::MppiParams& params, bool samples_may_match_tree);
void describe(config::FieldVisitor& v, models::TdMpc2ModelOptions& options);
// with_discount = false: the discount is train.gamma's (ezv2.gumbel).
void describe(config::FieldVisitor& v, search::GumbelParams& params, bool with_discount);
void describe(config::FieldVisitor& v, models::EzV2ModelOptions& options);

// The learners config.agent may name, in the order of their checkpoint codes (1, 2, ...).
const std::vector<std::string>& agent_kinds();

// Loads layered files and overrides into a fresh RunConfig (config::ConfigError on bad input).
RunConfig load_run_config(const std::vector<std::string>& files,
                          const std::vector<std::string>& overrides);
std::string dump_run_config(RunConfig& config, bool with_comments = false);
// The config reference as markdown (docs/config.md is its output).
std::string config_reference_markdown();

}  // namespace qwm
