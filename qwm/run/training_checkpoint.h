#pragma once
// The checkpoint file of a model training, `qwm train-wm` (qwm/world_model_training.h) and
// `qwm train-vwm` (qwm/video_world_model_training.h): an archive whose "magic" entry names the
// command, rewritten atomically (docs/reliability.md). The online runs' checkpoints are
// qwm/run_folder.h's. Every failure to read one is a single line naming the command.
#include <torch/serialize.h>

#include <cstdint>
#include <functional>
#include <string>

namespace qwm {

// Writes what `write_body` adds to `path` atomically (its folder made when missing).
void save_training_checkpoint(const std::string& path,
                              const std::function<void(torch::serialize::OutputArchive&)>& write_body);

// Opens `path` and hands the archive to `read_entries`, which reads every entry it needs. A
// missing or damaged file, or one that lacks an entry, is "'PATH' is missing, corrupt or not a
// COMMAND checkpoint" (or the zip check's first bad entry, models/zip_check.h).
void read_training_checkpoint(const std::string& path, const std::string& command,
                              const std::function<void(torch::serialize::InputArchive&)>& read_entries);

// Whether an entry read by read_training_checkpoint holds `magic`.
bool has_magic(const torch::Tensor& entry, int64_t magic);

// Runs `load` (the model's and optimisers' states into this training's modules): a state that
// does not fit them is "COMMAND checkpoint 'PATH' does not match these options: ...".
void load_training_state(const std::string& path, const std::string& command, const std::function<void()>& load);

}  // namespace qwm
