// `qwm export`: a run's acting policy as TorchScript, loadable with torch::jit::load (C++) and
// torch.jit.load (Python) without QWM; with a world model, also the search's world model and critic.
#include <fmt/format.h>

#include <memory>
#include <string>

#include "qwm/torchscript_export.h"
#include "tools/command_registry.h"

namespace {

qwm::cli::Command export_command("export", "write a run's acting policy as TorchScript: qwm export --run DIR --out policy.pt [--checkpoint best]",
    [](CLI::App& cmd) {
      auto run = std::make_shared<std::string>();
      auto out = std::make_shared<std::string>();
      auto checkpoint = std::make_shared<std::string>("latest");
      cmd.add_option("--run", *run, "run folder (runs/<name>) with a checkpoint")->required();
      cmd.add_option("--out", *out, "TorchScript file to write (policy.pt)")->required();
      cmd.add_option("--checkpoint", *checkpoint,
                     "which checkpoint: latest (default), best or eval-<env_steps> (train.keep_checkpoints)");
      cmd.callback([run, out, checkpoint] {
        const auto search_methods = qwm::export_run(*run, *out, *checkpoint);
        fmt::print("wrote {}: policy(obs) -> actions [B, A]; its obs_keys attribute lists the inputs (a state run: obs "
                   "[B, S], the keys concatenated; a pixel run: each camera uint8 [B, S, S, 3], proprio [B, P], tokens [B, L])\n",
                   *out);
        if (!search_methods.empty())  // docs/training.md, "Deploying QWM: the world model and the critic"
          fmt::print("  and the search's world_model(obs, action) -> next_obs [B, S] and critic(obs, action) -> q [B]\n");
      });
    });

}  // namespace
