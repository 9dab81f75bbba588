#include "qwm/video_world_model_report.h"

#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "envs/render/video_writer.h"

namespace qwm {

namespace {

nlohmann::json by_horizon(const std::map<int64_t, double>& values) {
  nlohmann::json out = nlohmann::json::object();
  for (const auto& [h, v] : values) out[std::to_string(h)] = v;
  return out;
}

// A uint8 [H, W, 3] tensor as an envs::Image.
envs::Image to_image(const torch::Tensor& pixels) {
  const auto c = pixels.round().clamp(0, 255).to(torch::kUInt8).contiguous();
  envs::Image image;
  image.height = static_cast<int>(c.size(0));
  image.width = static_cast<int>(c.size(1));
  image.channels = 3;
  image.pixels.assign(c.data_ptr<uint8_t>(), c.data_ptr<uint8_t>() + c.numel());
  return image;
}

torch::Tensor enlarge(const torch::Tensor& image, int64_t scale) {  // [H, W, 3] nearest
  return scale == 1 ? image : image.repeat_interleave(scale, 0).repeat_interleave(scale, 1);
}

}  // namespace

std::string stream_name(const std::string& camera) {
  const std::string suffix = "_rgb";
  if (camera.size() > suffix.size() && camera.compare(camera.size() - suffix.size(), suffix.size(), suffix) == 0)
    return camera.substr(0, camera.size() - suffix.size());
  return camera;
}

nlohmann::json video_report_json(const VideoTrainingReport& report, const std::vector<std::string>& cameras) {
  nlohmann::json json;
  for (size_t k = 0; k < cameras.size() && k < report.quality.streams.size(); ++k) {
    const auto& q = report.quality.streams[k];
    json["streams"][stream_name(cameras[k])] = {{"psnr", by_horizon(q.psnr)},
                                                {"copy_psnr", by_horizon(q.copy_psnr)},
                                                {"ssim", by_horizon(q.ssim)},
                                                {"copy_ssim", by_horizon(q.copy_ssim)}};
    if (k < report.reconstruction_psnr.size())
      json["reconstruction_psnr"][stream_name(cameras[k])] = report.reconstruction_psnr[k];
  }
  json["proprio_mse"] = by_horizon(report.quality.proprio_mse);
  json["copy_proprio_mse"] = by_horizon(report.quality.copy_proprio_mse);
  json["steps"] = report.steps;
  json["autoencoder_steps"] = report.autoencoder_steps;
  json["seconds"] = report.seconds;
  json["train_demos"] = report.train_demos;
  json["validation_demos"] = report.validation_demos;
  json["windows"] = report.quality.windows;
  return json;
}

void write_prediction_picture(models::VideoWorldModel& model, const VideoFrames& frames, const torch::Tensor& latents,
                              const std::vector<int64_t>& starts, int64_t samples, uint64_t seed,
                              const std::string& path) {
  if (starts.empty()) throw std::invalid_argument("write_prediction_picture: no frames to show");
  c10::InferenceMode guard;
  const auto index = torch::tensor(starts, torch::kLong);
  const int64_t rows = index.numel(), streams = model->options().streams();
  const int64_t size = frames.images.front().size(1), scale = size <= 64 ? 2 : 1;
  models::VideoState state = video_state_at(frames, latents, index);
  auto generator = at::detail::createCPUGenerator(seed);
  const auto next = model->sample_next(state, frames.actions.index_select(0, index), samples, generator);
  const auto decoded_now = model->decode(state.latents), decoded_next = model->decode(next.latents);
  const auto gap = torch::full({size * scale, 4, 3}, 255.0);
  std::vector<torch::Tensor> lines;
  for (int64_t r = 0; r < rows; ++r) {
    std::vector<torch::Tensor> cells;
    for (int64_t k = 0; k < streams; ++k) {
      const auto current = frames.images[k][starts[r]].to(torch::kFloat32);
      cells.push_back(enlarge(current, scale));
      cells.push_back(enlarge(frames.images[k][starts[r] + 1].to(torch::kFloat32), scale));
      for (int64_t s = 0; s < samples; ++s) {
        const auto predicted = models::predicted_frames(current.unsqueeze(0), decoded_now[k][r].unsqueeze(0),
                                                decoded_next[k][r * samples + s].unsqueeze(0));
        cells.push_back(enlarge(predicted[0], scale));
      }
      cells.push_back(gap);
    }
    lines.push_back(torch::cat(cells, 1));
    lines.push_back(torch::full({4, lines.back().size(1), 3}, 255.0));
  }
  envs::write_png(path, to_image(torch::cat(lines, 0)));
}

void write_rollout_video(models::VideoWorldModel& model, const VideoFrames& frames, const torch::Tensor& latents,
                         int64_t demo, int64_t max_steps, uint64_t seed, const std::string& path) {
  if (demo < 0 || demo >= static_cast<int64_t>(frames.demo_starts.size()))
    throw std::invalid_argument(fmt::format("write_rollout_video: no demo {}", demo));
  c10::InferenceMode guard;
  const int64_t first = frames.demo_starts[demo];
  const int64_t steps = std::min(max_steps, frames.demo_lengths[demo] - 1);
  const int64_t size = frames.images.front().size(1), scale = size <= 64 ? 2 : 1, streams = model->options().streams();
  const auto index = torch::tensor({first}, torch::kLong);
  models::VideoState state = video_state_at(frames, latents, index);
  const auto decoded_first = model->decode(state.latents);
  auto generator = at::detail::createCPUGenerator(seed);
  envs::VideoWriter writer(path, static_cast<int>(2 * streams * size * scale), static_cast<int>(size * scale), 20.0);
  for (int64_t t = 0; t <= steps; ++t) {
    if (t > 0) state = model->sample_next(state, frames.actions.narrow(0, first + t - 1, 1), 1, generator);
    const auto decoded = model->decode(state.latents);
    std::vector<torch::Tensor> cells;
    for (int64_t k = 0; k < streams; ++k) {
      const auto start = frames.images[k][first].to(torch::kFloat32).unsqueeze(0);
      cells.push_back(enlarge(frames.images[k][first + t].to(torch::kFloat32), scale));
      cells.push_back(enlarge(models::predicted_frames(start, decoded_first[k], decoded[k])[0], scale));
    }
    writer.write(to_image(torch::cat(cells, 1)));
  }
  writer.close();
}

}  // namespace qwm
