#include "qwm/run_config.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <stdexcept>

#include "envs/env.h"  // dense_reward_tasks
#include "envs/pixel_tasks.h"
#include "envs/task_registry.h"
#include "qwm/agent_registry.h"
#include "qwm/device.h"

namespace qwm {
namespace {

using config::any_value;
using config::at_least;
using config::between;

config::TextCodec activation_codec(models::Activation& activation) {
  return {[&activation] { return models::activation_name(activation); },
          [&activation](const std::string& text) { activation = models::parse_activation(text); }};
}

config::TextCodec aggregation_codec(search::Aggregation& aggregation) {
  return {[&aggregation] { return search::to_string(aggregation); },
          [&aggregation](const std::string& text) { aggregation = search::parse_aggregation(text); }};
}

}  // namespace

SearchAt parse_search_at(const std::string& text) {
  if (text == "none") return SearchAt::None;
  if (text == "sample") return SearchAt::Sample;
  if (text == "eval") return SearchAt::Eval;
  if (text == "both") return SearchAt::Both;
  throw std::invalid_argument("must be one of sample, eval, both, none");
}

std::string to_string(SearchAt at) {
  switch (at) {
    case SearchAt::None: return "none";
    case SearchAt::Sample: return "sample";
    case SearchAt::Eval: return "eval";
    case SearchAt::Both: return "both";
  }
  return "none";
}

WorldModelKind parse_world_model_kind(const std::string& text) {
  if (text == "learned") return WorldModelKind::Learned;
  if (text == "identity") return WorldModelKind::Identity;
  if (text == "simulator") return WorldModelKind::Simulator;
  throw std::invalid_argument("must be one of learned, identity, simulator");
}

std::string to_string(WorldModelKind kind) {
  switch (kind) {
    case WorldModelKind::Learned: return "learned";
    case WorldModelKind::Identity: return "identity";
    case WorldModelKind::Simulator: return "simulator";
  }
  return "learned";
}

KeepCheckpoints parse_keep_checkpoints(const std::string& text) {
  if (text == "none") return KeepCheckpoints::None;
  if (text == "best") return KeepCheckpoints::Best;
  if (text == "every_eval") return KeepCheckpoints::EveryEval;
  if (text == "both") return KeepCheckpoints::Both;
  throw std::invalid_argument("must be one of none, best, every_eval, both");
}

std::string to_string(KeepCheckpoints keep) {
  switch (keep) {
    case KeepCheckpoints::None: return "none";
    case KeepCheckpoints::Best: return "best";
    case KeepCheckpoints::EveryEval: return "every_eval";
    case KeepCheckpoints::Both: return "both";
  }
  return "none";
}

void ReplayConfig::describe(config::FieldVisitor& v) {
  v.field("offline_data", offline_data, "Robomimic HDF5 file of demonstrations (empty: online only)");
  v.field("filter_key", filter_key, "demos listed under mask/<filter_key> (empty: every demo)");
  v.field("obs_keys", obs_keys, "low-dim observation keys concatenated into the state, in order");
  v.field("capacity", capacity, "online ring-buffer size (transitions)", at_least(1));
  v.field("offline_ratio", offline_ratio,
          "share of every batch drawn from the demonstrations (symmetric sampling: 0.5)",
          between(0, 1));
}

void TrainConfig::describe(config::FieldVisitor& v) {
  v.field("start_steps", start_steps, "env steps before the first update", at_least(0));
  v.field("utd", utd, "critic updates per env step (update-to-data ratio)", at_least(1));
  v.field("batch", batch, "transitions per critic / actor update", at_least(1));
  v.field("gamma", gamma, "TD discount", between(0, 1));
  v.field("tau", tau, "Polyak rate of the target critics", between(0, 1));
  v.field("lr", lr, "Adam learning rate (actor, critic, temperature, flow)", between(0, 1));
  v.field("env_steps", env_steps, "total env steps of the run", at_least(1));
  v.field("eval_every", eval_every, "env steps between evaluations (0: only at the end)", at_least(0));
  v.field("eval_episodes", eval_episodes, "episodes per evaluation (fixed seeds)", at_least(1));
  v.field("eval_parallel", eval_parallel, "evaluation episodes stepped together", between(1, 1024));
  v.field("eval_video", eval_video,
          "per evaluation, a grid of 8 agentview frames of its first episode as the image eval_frames in tb/ "
          "(pixel tasks; docs/training.md \"TensorBoard\")");
  v.field("num_envs", num_envs, "training envs stepped together, one batched act (or search) for all", between(1, 1024));
  v.field("overlap", overlap,
          "act and step the envs on one thread while the learner updates on another, with a policy one "
          "step behind (deterministic; each side on one LibTorch thread, --threads is not used)");
  v.field("actor_sync_every", actor_sync_every,
          "with several processes (qwm launch): rounds of actor steps between the learner's weight broadcasts "
          "(1: every round; the actors' policy is at most this many rounds behind)",
          between(1, 1'000'000));
  v.field("checkpoint_every", checkpoint_every,
          "env steps between checkpoints (written at the next episode end; 0: only at the end)",
          at_least(0));
  v.text("keep_checkpoints",
         {[this] { return to_string(keep_checkpoints); },
          [this](const std::string& text) { keep_checkpoints = parse_keep_checkpoints(text); }},
         "agents kept at evaluations beside latest.pt: none | best (checkpoints/best.pt, the highest eval success, "
         "the earliest of ties) | every_eval (checkpoints/eval-<env_steps>.pt) | both; read with --checkpoint "
         "(docs/training.md \"Kept checkpoints\")");
  v.field("log_every", log_every, "env steps between rows of training metrics", at_least(1));
  v.field("backup_entropy", backup_entropy, "RLPD: subtract alpha log pi in the TD target");
  v.field("init_temperature", init_temperature, "initial SAC temperature alpha", at_least(1e-8));
  v.field("target_entropy_scale", target_entropy_scale,
          "target entropy = -scale * action_dim", any_value());
  v.field("horizon", horizon, "episode length in env steps (0: the task default)", at_least(0));
  v.field("dense_reward", dense_reward,
          "the task's staged reward in place of the sparse one (lift: robosuite's reaching + grasping + lifting); "
          "success then no longer ends a training episode, and the demos' rewards are recomputed from their states "
          "(docs/envs.md \"Dense reward\")");
  v.field("progress", progress, "draw a progress bar on stderr");
}

void ExpoConfig::describe(config::FieldVisitor& v) {
  v.field("otf_samples", otf_samples,
          "base actions of the on-the-fly policy (each is edited: 2N candidates)", at_least(1));
  v.field("ema_rate", ema_rate, "EMA rate of the acting copy of the flow policy", between(0, 1));
  v.text("proposal",
         {[this] { return search::to_string(proposal); },
          [this](const std::string& text) { proposal = search::parse_expo_proposal(text); }},
         "search candidates: edited (n edited samples) | base_and_edited (n/2 base + n/2 edits) | "
         "otf (n OTF picks)");
  v.text("act_critic",
         {[this] { return search::to_string(act_critic); },
          [this](const std::string& text) { act_critic = search::parse_critic_reduction(text); }},
         "how acting ranks the OTF candidates, forms as search.critic: mean (the paper) | target_min2 "
         "(EXPO's code: a random pair of target critics) | ...");
}

void IdqlConfig::describe(config::FieldVisitor& v) {
  v.field("samples", samples, "flow samples ranked by the critics' min when acting (best-of-N)", between(1, 4096));
  v.field("expectile", expectile, "expectile of V's regression on the min-pair target Q of data actions",
          between(0.5, 0.999));
}

// FQL's one-step policy as in its code: 4 x 512, GELU, no LayerNorm.
FqlConfig::FqlConfig() {
  policy.hidden_sizes = {512, 512, 512, 512};
  policy.activation = models::Activation::GELU;
}

void FqlConfig::describe(config::FieldVisitor& v) {
  v.field("alpha", alpha, "weight of the distillation term |mu(s, z) - flow(s, z)|^2 (FQL tunes 0.03..1000)",
          at_least(0));
  v.field("normalize_q", normalize_q, "divide the policy's Q term by mean |Q| (no gradient)");
  v.section("policy", "the one-step policy mu([s, z])", [this](config::FieldVisitor& s) {
    s.field("hidden_sizes", policy.hidden_sizes, "hidden widths", at_least(1));
    s.field("layer_norm", policy.layer_norm, "LayerNorm after every hidden Linear");
    s.text("activation", activation_codec(policy.activation), "relu | silu | gelu | tanh");
  });
}

void AwrConfig::describe(config::FieldVisitor& v) {
  v.field("expectile", expectile, "expectile of V's regression on r + gamma V_target(s') (0.5: plain TD)",
          between(0.5, 0.999));
  v.field("beta", beta, "advantage temperature: weight = min(exp(A / beta), max_weight)", at_least(1e-6));
  v.field("max_weight", max_weight, "cap of the advantage weights", at_least(1e-6));
}

void DsrlConfig::describe(config::FieldVisitor& v) {
  v.field("noise_scale", noise_scale, "bound of the noise the actor picks for the frozen-map flow (DSRL: 1.5)",
          at_least(1e-6));
}

void QsmConfig::describe(config::FieldVisitor& v) {
  v.field("beta", beta, "the policy's score matches beta grad_a Q at noisy actions", at_least(0));
  v.field("bc_weight", bc_weight, "weight of the behaviour-cloning term", at_least(0));
}

void QamConfig::describe(config::FieldVisitor& v) {
  v.field("beta", beta, "inverse temperature of the target policy base(a|s) exp(beta Q) (qam: 0.3)", at_least(0));
  v.field("grad_clip", grad_clip, "global gradient-norm clip of the flow updates (0: off)", at_least(0));
}

void WorldModelConfig::describe(config::FieldVisitor& v) {
  v.field("path", path, "DynamicsModel checkpoint from `qwm train-wm` (empty: no world model)");
  v.text("kind",
         {[this] { return to_string(kind); },
          [this](const std::string& text) { kind = parse_world_model_kind(text); }},
         "what the search steps: learned (world_model.path) | identity (s' = s) | simulator (the task's own "
         "physics, an oracle; docs/search.md \"Bounds\")");
  v.section("model", "dynamics model architecture (train-wm)",
            [this](config::FieldVisitor& s) { qwm::describe(s, model); });
  v.field("steps", steps, "pretraining gradient steps", at_least(1));
  v.field("batch", batch, "pretraining batch size", at_least(1));
  v.field("lr", lr, "pretraining Adam learning rate", between(0, 1));
  v.field("validation_fraction", validation_fraction, "share of demos held out for validation",
          between(0, 0.9));
  v.field("eval_every", eval_every, "pretraining steps between validation reports", at_least(1));
  v.field("checkpoint_every", checkpoint_every,
          "pretraining steps between training checkpoints, for `qwm train-wm --resume` (0: at the end)", at_least(0));
  v.field("bucket_kb", bucket_kb,
          "several processes: KiB of gradients per all-reduce bucket, started while backward goes on", between(1, 1 << 20));
}

void SearchConfig::describe(config::FieldVisitor& v) {
  qwm::describe(v, params);
  v.text("at",
         {[this] { return to_string(at); },
          [this](const std::string& text) { at = parse_search_at(text); }},
         "where the search chooses actions: sample | eval | both | none");
  v.text("critic",
         {[this] { return search::to_string(critic); },
          [this](const std::string& text) { critic = search::parse_critic_reduction(text); }},
         "ensemble reduction scoring search nodes: mean | min | max | min2 (random pair) | "
         "lcb(k) (mean - k std), of the online critics or, prefixed target_, the target ones");
  v.field("budget_ms", budget_ms,
          "time budget per decision in ms (0: none): N shrinks first, then K and N_leaf, then D, to fit it "
          "(decisions then depend on timing)",
          at_least(0));
  v.text("planner",
         {[this] { return search::to_string(planner); },
          [this](const std::string& text) { planner = search::parse_planner_kind(text); }},
         "decision-time planner: tree (the paper's search) | mppi (search.mppi.*) | gumbel (EfficientZero V2's, "
         "search.gumbel.*); docs/search.md \"Planners\"");
  v.section("mppi", "MPPI over the world model, policy and critic (search.planner = mppi)",
            [this](config::FieldVisitor& s) { qwm::describe(s, mppi, /*samples_may_match_tree=*/true); });
  v.section("gumbel", "EfficientZero V2's sampled Gumbel search over the world model, policy and critic (search.planner = gumbel)",
            [this](config::FieldVisitor& s) { qwm::describe(s, gumbel, /*with_discount=*/true); });
}

void describe(config::FieldVisitor& s, search::GumbelParams& gumbel, bool with_discount) {
  s.field("root_samples", gumbel.root_samples, "sampled root actions (the arms of sequential halving)", at_least(1));
  s.field("policy_samples", gumbel.policy_samples, "root actions kept as the policy drew them; the others are widened",
          at_least(0));
  s.field("widen", gumbel.widen, "spread of the widened root actions about the draws' mean, in multiples of theirs",
          between(0, 100));
  s.field("inner_samples", gumbel.inner_samples, "policy draws at an inner node when it is first expanded", at_least(1));
  s.field("simulations", gumbel.simulations, "simulations per root (sequential halving's budget)", at_least(1));
  s.field("c_visit", gumbel.c_visit, "sigma(q) = (c_visit + max visits) c_scale q", between(0, 1e9));
  s.field("c_scale", gumbel.c_scale, "see c_visit", between(0, 1e9));
  if (with_discount) s.field("discount", gumbel.discount, "discount of the simulated returns", between(0, 1));
  s.field("noise", gumbel.noise, "draw Gumbel noise at the root while collecting (EZ-V2 draws none for continuous actions)");
}

void describe(config::FieldVisitor& s, search::MppiParams& mppi, bool samples_may_match_tree) {
  s.field("horizon", mppi.horizon, "H: steps of each action sequence", at_least(1));
  s.field("iterations", mppi.iterations, "refits of the sampling distribution", at_least(1));
  if (samples_may_match_tree)
    s.field("samples", mppi.samples, "sequences per iteration, the policy's included (0: match the tree search's network rows)",
            at_least(0));
  else
    s.field("samples", mppi.samples, "sequences per iteration, the policy's included", at_least(1));
  s.field("policy_samples", mppi.policy_samples, "sequences that are rollouts of the policy", at_least(0));
  s.field("elites", mppi.elites, "best sequences the distribution is refit to (at most samples)", at_least(1));
  s.field("temperature", mppi.temperature, "multiplies G - max G in the elite weights", between(1e-9, 1e9));
  s.field("min_std", mppi.min_std, "lower bound of the per-step std", between(0, 10));
  s.field("max_std", mppi.max_std, "upper bound (and start) of the per-step std", between(0, 10));
  s.field("discount", mppi.discount, "discount of the sequence value G", between(0, 1));
  s.field("warm_start", mppi.warm_start, "start a continuing episode from its previous mean, shifted by one step");
  s.field("centre_on_policy", mppi.centre_on_policy,
          "start every decision's sampling mean at the first policy sequence (not TD-MPC2's; needs policy_samples >= 1)");
}

namespace {
// The two-hot bins of a model's `heads` (tdmpc2.model, ezv2.model).
void describe_two_hot(config::FieldVisitor& v, models::TwoHot& two_hot, const std::string& heads) {
  v.field("bins", two_hot.bins, "two-hot bins of the " + heads, at_least(2));
  v.field("vmin", two_hot.vmin, "lowest bin, in symlog space", any_value());
  v.field("vmax", two_hot.vmax, "highest bin, in symlog space", any_value());
}
}  // namespace

void describe(config::FieldVisitor& v, models::TdMpc2ModelOptions& o) {
  v.field("latent_dim", o.latent_dim, "size of the latent state z", at_least(1));
  v.field("encoder_dim", o.encoder_dim, "hidden width of the encoder", at_least(1));
  v.field("encoder_layers", o.encoder_layers, "encoder layers counting its output layer (hidden: this - 1, at least 1)",
          at_least(1));
  v.field("mlp_dim", o.mlp_dim, "hidden width of dynamics, reward, Q heads and prior (2 hidden layers each)", at_least(1));
  v.field("simnorm_group", o.simnorm_group, "SimNorm group size (must divide latent_dim)", at_least(1));
  v.field("q_heads", o.q_heads, "Q heads (stacked weights)", at_least(2));
  describe_two_hot(v, o.two_hot, "reward and Q heads");
  v.field("log_std_min", o.log_std_min, "lower bound of the prior's log std", any_value());
  v.field("log_std_max", o.log_std_max, "upper bound of the prior's log std", any_value());
}

void TdMpc2Config::describe(config::FieldVisitor& v) {
  v.section("model", "TD-MPC2's encoder, latent dynamics, reward, Q heads and prior",
            [this](config::FieldVisitor& s) { qwm::describe(s, model); });
  v.field("horizon", horizon, "steps of each training window (the losses' horizon)", between(1, 64));
  v.field("rho", rho, "weight rho^t of window step t in every loss", between(0, 1));
  v.field("consistency_coef", consistency_coef, "weight of the latent consistency loss", at_least(0));
  v.field("reward_coef", reward_coef, "weight of the reward cross-entropy", at_least(0));
  v.field("value_coef", value_coef, "weight of the Q cross-entropy", at_least(0));
  v.field("entropy_coef", entropy_coef, "weight of the prior's scaled entropy", at_least(0));
  v.field("encoder_lr_scale", encoder_lr_scale, "the encoder's learning rate is train.lr times this", between(0, 10));
  v.field("grad_clip", grad_clip, "gradient-norm clip of the model and of the prior", between(1e-9, 1e9));
  v.field("tau", tau, "Polyak rate of the target Q heads and of the running Q scale", between(0, 1));
  v.field("padded_windows", padded_windows,
          "windows may start at any step and run past the episode's end, the padding masked out of every loss "
          "(EfficientZero's windows; TD-MPC2's own lie inside one episode)");
  v.field("plan", plan, "act by MPPI over the latent model (false: the prior alone, TD-MPC2's mpc=false)");
  v.section("mppi", "TD-MPC2's planner over its latent model",
            [this](config::FieldVisitor& s) { qwm::describe(s, mppi, /*samples_may_match_tree=*/false); });
}

void describe(config::FieldVisitor& v, models::EzV2ModelOptions& o) {
  v.field("latent_dim", o.latent_dim, "size of the latent state", at_least(1));
  v.field("block_dim", o.block_dim, "hidden width of every residual block", at_least(1));
  v.field("blocks", o.blocks, "residual blocks of the representation and of the dynamics", at_least(1));
  v.field("action_embed_dim", o.action_embed_dim, "size of the dynamics' action embedding", at_least(1));
  v.field("head_dim", o.head_dim, "hidden width of the reward, value and policy heads (2 hidden layers each)", at_least(1));
  v.field("projection_dim", o.projection_dim, "hidden width of the consistency loss's projection and prediction heads",
          at_least(1));
  v.field("min_std", o.min_std, "the policy's std floor", between(1e-6, 10));
  describe_two_hot(v, o.two_hot, "reward and value heads");
}

void EzV2Config::describe(config::FieldVisitor& v) {
  v.section("model", "EZ-V2's representation, dynamics, reward, value, policy and consistency heads",
            [this](config::FieldVisitor& s) { qwm::describe(s, model); });
  v.field("unroll", unroll, "K: dynamics steps of each training window (the losses' horizon)", between(1, 64));
  v.field("reward_coef", reward_coef, "weight of the reward cross-entropy", at_least(0));
  v.field("value_coef", value_coef, "weight of the value cross-entropy", at_least(0));
  v.field("policy_coef", policy_coef, "weight of the policy loss towards the reanalysed search", at_least(0));
  v.field("consistency_coef", consistency_coef, "weight of the negative cosine consistency loss", at_least(0));
  v.field("entropy_coef", entropy_coef, "weight of the policy's entropy bonus", at_least(0));
  v.field("weight_decay", weight_decay, "Adam's L2 weight decay", between(0, 1));
  v.field("warmup", warmup, "updates of linear learning-rate warm-up (0: none)", at_least(0));
  v.field("grad_clip", grad_clip, "gradient-norm clip of the joint loss", between(1e-9, 1e9));
  v.field("target_every", target_every, "updates between copies of the model into the target that bootstraps and reanalyses",
          at_least(1));
  v.field("plan", plan, "act by the Gumbel search over the latent model (false: the policy head alone)");
  v.section("gumbel", "EZ-V2's search over its latent model, for acting and for the reanalysed policy targets",
            [this](config::FieldVisitor& s) { qwm::describe(s, gumbel, /*with_discount=*/false); });
}

const std::vector<std::string>& agent_kinds() {
  static const std::vector<std::string> kinds = agent_kinds_where(nullptr);  // qwm/agent_registry.cpp
  return kinds;
}

RunConfig::RunConfig() = default;

void RunConfig::describe(config::FieldVisitor& v) {
  v.field("name", name, "run name: files go to <runs_dir>/<name>/ (empty: <agent>-<task>-s<seed>)");
  v.field("task", task, "environment: " + envs::task_choices_text());
  v.field("agent", agent, "learner (docs/training.md)", agent_kinds());
  v.field("seed", seed, "one seed for torch, envs and samplers", at_least(0));
  v.field("device", device,
          "torch device of the networks, the search, the replay and train-wm / train-vwm: cpu | cuda | cuda:N "
          "(cuda: cuda:LOCAL_RANK; the program's --device replaces it)");
  v.field("threads", threads, "LibTorch threads (0: keep the program's --threads)", at_least(0));
  v.field("runs_dir", runs_dir, "folder holding the run folders");
  v.section("replay", replay, "offline demonstrations and online replay");
  v.section("train", train, "online training protocol");
  v.section("critic", "Q ensemble", [this](config::FieldVisitor& s) { qwm::describe(s, critic); });
  v.section("actor", "RLPD tanh-Gaussian actor",
            [this](config::FieldVisitor& s) { qwm::describe(s, actor); });
  v.section("flow", "EXPO flow-matching base policy",
            [this](config::FieldVisitor& s) { qwm::describe(s, flow); });
  v.section("edit", "EXPO edit policy", [this](config::FieldVisitor& s) { qwm::describe(s, edit); });
  v.section("expo", expo, "EXPO on-the-fly policy");
  v.section("value", "state value V(s) of idql and awr", [this](config::FieldVisitor& s) { qwm::describe(s, value); });
  v.section("idql", idql, "IDQL (flow variant): expectile V, best-of-N acting");
  v.section("fql", fql, "FQL: one-step policy distilled from the flow");
  v.section("awr", awr, "search with V: TD-expectile V and an advantage-weighted flow policy");
  v.section("dsrl", dsrl, "DSRL: a SAC actor (actor.*) in the noise space of the flow");
  v.section("qsm", qsm, "QSM: the flow's implied score matched to beta grad_a Q");
  v.section("qam", qam, "QAM: a flow fine-tuned by adjoint matching towards base exp(beta Q)");
  v.section("tdmpc2", tdmpc2, "TD-MPC2: latent model, losses and MPPI planner (docs/training.md \"TD-MPC2\")");
  v.section("ezv2", ezv2, "EfficientZero V2: latent model, losses and Gumbel search (docs/training.md \"EfficientZero V2\")");
  v.section("world_model", world_model, "frozen world model used by the search");
  v.section("search", search, "world-model tree search (docs/search.md)");
  v.section("pixel", pixel, "pixel tasks: cameras, proprioception and the image encoder");
  v.section("video_world_model", video_world_model, "the pixel tasks' video world model (train-vwm)");
  v.section("compute", compute, "numeric precision (mixed precision: docs/performance.md)");
}

void VideoWorldModelConfig::describe(config::FieldVisitor& v) {
  auto& t = training;
  v.field("path", path, "VideoWorldModel checkpoint from `qwm train-vwm` (empty: none)");
  v.section("model", "video world model architecture", [&t](config::FieldVisitor& s) { qwm::describe(s, t.model); });
  v.field("autoencoder_steps", t.autoencoder_steps, "autoencoder reconstruction steps (stage 1)", at_least(0));
  v.field("steps", t.steps, "denoiser steps (stage 2)", at_least(1));
  v.field("batch", t.batch, "frames (stage 1) or clips (stage 2) per step", at_least(1));
  v.field("autoencoder_lr", t.autoencoder_lr, "autoencoder Adam learning rate", between(0, 1));
  v.field("lr", t.lr, "denoiser Adam learning rate", between(0, 1));
  v.field("clip_length", t.clip_length,
          "transitions per training clip, unrolled on the model's own predictions (paper: 4)", between(1, 16));
  v.field("balance_streams", t.balance_streams,
          "weigh each camera's latent error by 1 / its mean squared latent change (a camera where little moves counts as much)");
  v.field("validation_fraction", t.validation_fraction, "share of demos held out", between(0, 0.9));
  v.field("horizons", t.horizons, "open-loop horizons scored (PSNR, SSIM, proprio)", at_least(1));
  v.field("eval_windows", t.eval_windows, "held-out windows per evaluation", at_least(1));
  v.field("eval_every", t.eval_every, "denoiser steps between evaluations (0: at the end)", at_least(0));
  v.field("checkpoint_every", t.checkpoint_every, "steps between training checkpoints (0: at the end)", at_least(0));
  v.field("bucket_kb", t.bucket_kb,
          "several processes: KiB of gradients per all-reduce bucket, started while backward goes on", between(1, 1 << 20));
  v.field("picture_samples", picture_samples, "K predictions per row of predictions.png", between(1, 8));
}

void PixelConfig::describe(config::FieldVisitor& v) {
  v.field("image_size", image_size, "camera image height = width (LIBERO 128; the pixel cpu profile 64)",
          between(16, 1024));
  v.field("cameras", cameras, "image keys the agent sees, in order (agentview_rgb, eye_in_hand_rgb)");
  v.field("proprio_keys", proprio_keys, "low-dim keys concatenated into the proprioception, in order");
  v.field("instruction", instruction, "feed the instruction's token embedding to the agent");
  v.field("instruction_dim", instruction_dim, "size of the instruction embedding", at_least(1));
  v.field("frame_stack", frame_stack, "frames stacked on the channel axis", between(1, 8));
  v.field("conv_channels", conv_channels, "channels of every conv layer (DrQ-v2: 32)", at_least(1));
  v.field("conv_layers", conv_layers, "3x3 conv layers, the first with stride 2 (DrQ-v2: 4)", between(1, 8));
  v.field("feature_dim", feature_dim, "encoder output per camera (Linear, LayerNorm, tanh; DrQ-v2: 50)",
          at_least(1));
  v.field("shift_pad", shift_pad, "random-shift augmentation pad in updates (0: off)", between(0, 16));
}

void ComputeConfig::describe(config::FieldVisitor& v) {
  v.text("dtype",
         {[this] { return dtype == c10::ScalarType::BFloat16 ? std::string("bfloat16") : std::string("float32"); },
          [this](const std::string& text) {
            if (text == "float32") dtype = c10::ScalarType::Float;
            else if (text == "bfloat16") dtype = c10::ScalarType::BFloat16;
            else throw std::invalid_argument("must be float32 or bfloat16");
          }},
         "float32 | bfloat16: bfloat16 runs the critic ensemble's matrix multiplies (its update, TD targets, search "
         "and acting) and the search's state world model in bf16 with float32 accumulation, weights, Adam, LayerNorm "
         "and losses, and the pixel networks' convolutions; CPU only (docs/performance.md \"bfloat16 critic "
         "update\")");
  v.field("channels_last", channels_last,
          "the pixel encoder and the frame autoencoders keep activations in NHWC, oneDNN's fast layout (the video "
          "world model's U-Net stays NCHW, faster there; docs/performance.md \"Pixel networks: channels-last and "
          "bfloat16\")");
}

std::string RunConfig::run_name() const {
  return name.empty() ? fmt::format("{}-{}-s{}", agent, task, seed) : name;
}

void describe(config::FieldVisitor& v, models::CriticEnsembleOptions& o) {
  v.field("ensemble_size", o.ensemble_size, "number of Q networks", at_least(2));
  v.field("hidden_sizes", o.hidden_sizes, "hidden widths (RLPD 256,256; EXPO 256,256,256)", at_least(1));
  v.field("layer_norm", o.layer_norm, "LayerNorm after every hidden Linear");
  v.text("activation", activation_codec(o.activation), "relu | silu | gelu | tanh");
}

void describe(config::FieldVisitor& v, models::GaussianActorOptions& o) {
  v.field("hidden_sizes", o.hidden_sizes, "hidden widths", at_least(1));
  v.field("layer_norm", o.layer_norm, "LayerNorm after every hidden Linear");
  v.text("activation", activation_codec(o.activation), "relu | silu | gelu | tanh");
  v.field("log_std_min", o.log_std_min, "lower clamp of log std", any_value());
  v.field("log_std_max", o.log_std_max, "upper clamp of log std", any_value());
}

void describe(config::FieldVisitor& v, models::FlowPolicyOptions& o) {
  v.field("time_embedding_dim", o.time_embedding_dim, "Fourier time features (even)", at_least(2));
  v.field("fourier_init_std", o.fourier_init_std, "std of the initial frequencies", at_least(0));
  v.field("blocks", o.blocks, "residual blocks", at_least(1));
  v.field("width", o.width, "residual width", at_least(1));
  v.field("block_expansion", o.block_expansion, "inner width multiplier (EXPO's code: 4)", at_least(1));
  v.field("layer_norm", o.layer_norm, "LayerNorm in every block");
  v.text("activation", activation_codec(o.activation), "relu | silu | gelu | tanh");
  v.field("sampling_steps", o.sampling_steps, "Euler steps from noise to action", at_least(1));
  v.field("action_clip", o.action_clip, "samples are clipped to [-clip, clip]", at_least(0));
  v.field("clip_each_step", o.clip_each_step, "clip after every Euler step, not only the last (QSM's sampler)");
}

void describe(config::FieldVisitor& v, models::EditPolicyOptions& o) {
  v.field("hidden_sizes", o.hidden_sizes, "hidden widths", at_least(1));
  v.field("layer_norm", o.layer_norm, "LayerNorm after every hidden Linear");
  v.text("activation", activation_codec(o.activation), "relu | silu | gelu | tanh");
  v.field("beta", o.beta, "edit scale: edited = base + beta tanh(u)", at_least(0));
  v.field("log_std_min", o.log_std_min, "lower clamp of log std", any_value());
  v.field("log_std_max", o.log_std_max, "upper clamp of log std", any_value());
  v.field("clip_to_bounds", o.clip_to_bounds, "clip the edited action to [-1, 1]");
}

void describe(config::FieldVisitor& v, models::ValueNetOptions& o) {
  v.field("hidden_sizes", o.hidden_sizes, "hidden widths", at_least(1));
  v.field("layer_norm", o.layer_norm, "LayerNorm after every hidden Linear");
  v.text("activation", activation_codec(o.activation), "relu | silu | gelu | tanh");
}

void describe(config::FieldVisitor& v, models::DynamicsModelOptions& o) {
  v.field("hidden_sizes", o.hidden_sizes, "hidden widths", at_least(1));
  v.field("layer_norm", o.layer_norm, "LayerNorm after every hidden Linear");
  v.text("activation", activation_codec(o.activation), "relu | silu | gelu | tanh");
  v.field("ensemble_size", o.ensemble_size, "members (sample k uses member k % M)", at_least(1));
  v.field("gaussian", o.gaussian, "Gaussian head (stochastic: K > 1 meaningful)");
  v.field("log_std_min", o.log_std_min, "Gaussian head: lower log-std bound", any_value());
  v.field("log_std_max", o.log_std_max, "Gaussian head: upper log-std bound", any_value());
  v.field("min_std", o.min_std, "floor of the normalisation stds", at_least(0));
}

void describe(config::FieldVisitor& v, models::VideoWorldModelOptions& o) {
  v.section("autoencoder", "per-camera latent autoencoder", [&o](config::FieldVisitor& s) {
    s.field("width", o.autoencoder.width, "conv channels", at_least(1));
    s.field("downsamples", o.autoencoder.downsamples, "stride-2 stages (latent side = image_size / 2^d)", between(1, 6));
    s.field("latent_channels", o.autoencoder.latent_channels, "latent channels per camera", at_least(1));
  });
  v.field("width", o.width, "U-Net channels at the latent resolution (twice that at half)", at_least(1));
  v.field("condition_dim", o.condition_dim, "conditioning vector (noise level, action, instruction, proprio)",
          at_least(1));
  v.field("action_hidden", o.action_hidden, "hidden width of the 3-layer action encoder", at_least(1));
  v.field("groups", o.groups, "GroupNorm groups (divide width)", at_least(1));
  v.field("instruction_dim", o.instruction_dim, "instruction token embedding", at_least(1));
  v.field("sampling_steps", o.sampling_steps, "Euler steps per prediction", between(1, 4));
  v.field("context_noise", o.context_noise, "max std of the training noise on the current latents", between(0, 10));
}

void describe(config::FieldVisitor& v, search::SearchParams& p) {
  v.field("n", p.n, "N: candidate actions per state node", at_least(1));
  v.field("k", p.k, "K: world-model samples per action", at_least(1));
  v.field("depth", p.depth, "D: world-model steps (0: best-of-N by Q)", at_least(0));
  v.field("beam", p.beam, "J: surviving paths per root action (0: full tree)", at_least(0));
  v.field("n_leaf", p.n_leaf, "N_leaf: actions sampled at depth D", at_least(1));
  v.field("lambda", p.lambda, "tree-search value discount (not the TD gamma)", between(0, 1));
  v.text("agg_node", aggregation_codec(p.agg_node),
         "aggregation at intermediate nodes: max | mean | min | softmax(b) | logsumexp(b)");
  v.text("agg_leaf", aggregation_codec(p.agg_leaf), "aggregation over the N_leaf leaf Q values");
  v.text("agg_branch", aggregation_codec(p.agg_branch), "aggregation over the K world-model branches");
  v.text("combine",
         {[&p] { return search::to_string(p.combine); },
          [&p](const std::string& text) { p.combine = search::parse_combine(text); }},
         "mixing of V_Q and V_r: sum | mean | weighted");
  v.field("alpha", p.alpha, "weight of V_Q when combine = weighted", between(0, 1));
  v.text("select",
         {[&p] { return search::to_string(p.select); },
          [&p](const std::string& text) { p.select = search::parse_select(text); }},
         "root choice: argmax | softmax(temperature)");
  v.field("collapse_deterministic", p.collapse_deterministic,
          "call a deterministic world model once and broadcast to the K copies");
  v.field("anchor", p.anchor, "root candidate 0 is the policy's own action (N - 1 are sampled)");
  v.field("margin", p.margin,
          "with anchor: override the policy only when the score gain exceeds margin * the critic's "
          "ensemble std of the difference (0: plain argmax)",
          at_least(0));
}

RunConfig load_run_config(const std::vector<std::string>& files,
                          const std::vector<std::string>& overrides) {
  RunConfig run;
  config::load(config::describer(run), {files, overrides});
  if (!device_override().empty()) run.device = device_override();
  if (!is_device_name(run.device)) throw config::ConfigError(fmt::format("device '{}': use cpu, cuda or cuda:N", run.device));
  if (run.compute.dtype == c10::ScalarType::BFloat16 && run.device != "cpu")
    throw config::ConfigError(fmt::format("compute.dtype = bfloat16 is the CPU's (oneDNN) mixed precision; on '{}' "
                                          "use float32 (docs/performance.md \"bfloat16 critic update\")", run.device));
  run.video_world_model.training.model.compute = run.compute.conv();  // reaches train-vwm's model
  if (run.name == "." || run.name == ".." || run.name.find('/') != std::string::npos)
    throw config::ConfigError(fmt::format("name '{}' must be a folder name inside runs_dir (no '/', not . or ..)", run.name));
  try {
    run.search.params.validate();
  } catch (const std::invalid_argument& e) {
    throw config::ConfigError(std::string("search: ") + e.what());
  }
  if (run.train.dense_reward) {
    const auto tasks = envs::dense_reward_tasks();
    if (std::find(tasks.begin(), tasks.end(), run.task) == tasks.end())
      throw config::ConfigError(fmt::format("train.dense_reward: task '{}' has no dense reward (tasks with one: {})",
                                            run.task, fmt::join(tasks, ", ")));
  }
  if (run.train.eval_video && !envs::is_pixel_task(run.task))
    throw config::ConfigError(fmt::format("train.eval_video: the evaluation of a state task ('{}') is not rendered yet, "
                                          "only that of a pixel task (docs/training.md \"TensorBoard\")",
                                          run.task));
  if (run.search.planner != search::PlannerKind::Tree) {
    if (run.search.budget_ms > 0) throw config::ConfigError("search.budget_ms works with search.planner = tree only");
    if (run.search.params.margin > 0) throw config::ConfigError("search.margin works with search.planner = tree only");
  }
  if (run.search.planner == search::PlannerKind::Gumbel) {
    try {
      run.search.gumbel.validate();
    } catch (const std::invalid_argument& e) {
      throw config::ConfigError(e.what());
    }
  }
  if (run.agent == "ezv2") {
    try {
      run.ezv2.gumbel.validate();
    } catch (const std::invalid_argument& e) {
      const std::string message = e.what(), prefix = "search.gumbel.";  // the params' own name for their section
      throw config::ConfigError("ezv2.gumbel." + (message.rfind(prefix, 0) == 0 ? message.substr(prefix.size()) : message));
    }
  }
  if (run.search.planner == search::PlannerKind::Mppi) {
    auto mppi = run.search.mppi;
    if (mppi.samples == 0) mppi.samples = mppi.policy_samples + 1;  // resolved against the tree when the policy is built
    try {
      mppi.validate();
    } catch (const std::invalid_argument& e) {
      throw config::ConfigError(e.what());
    }
  }
  return run;
}

std::string dump_run_config(RunConfig& run, bool with_comments) {
  return config::dump(config::describer(run), with_comments);
}

std::string config_reference_markdown() {
  RunConfig defaults;
  std::string out =
      "# Config reference\n\n"
      "Generated by `qwm config reference > docs/config.md`; do not edit by hand.\n"
      "Every key can be set in a YAML file (`--config F`, several merge left to right) or as\n"
      "`key=value` on the command line (`qwm train --config configs/rlpd/lift.yaml train.utd=2`).\n\n"
      "| key | type | default | meaning |\n|---|---|---|---|\n";
  for (const auto& info : config::list_keys(config::describer(defaults))) {
    std::string doc = info.doc;
    for (auto& c : doc) if (c == '|') c = '/';
    std::string value = info.default_value;
    for (auto& c : value) if (c == '|') c = '/';
    out += fmt::format("| `{}` | {} | `{}` | {} |\n", info.key, info.type, value, doc);
  }
  return out;
}

}  // namespace qwm
