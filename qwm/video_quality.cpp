#include "qwm/video_quality.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace qwm {

namespace {

void require_same_images(const torch::Tensor& a, const torch::Tensor& b, const char* what) {
  if (!a.defined() || !b.defined() || a.dim() != 4 || a.sizes() != b.sizes())
    throw std::invalid_argument(fmt::format("{}: expected two image batches [B, H, W, C] of one shape", what));
}

}  // namespace

double mean_psnr(const torch::Tensor& predicted, const torch::Tensor& truth) {
  require_same_images(predicted, truth, "mean_psnr");
  torch::NoGradGuard no_grad;
  const auto mse = (predicted.to(torch::kFloat64) - truth.to(torch::kFloat64)).pow(2).mean({1, 2, 3});
  const auto psnr = torch::where(mse.gt(0), 10 * torch::log10(255.0 * 255.0 / mse), torch::full_like(mse, 100.0));
  return psnr.mean().item<double>();
}

double mean_ssim(const torch::Tensor& predicted, const torch::Tensor& truth) {
  require_same_images(predicted, truth, "mean_ssim");
  if (predicted.size(1) < 11 || predicted.size(2) < 11)
    throw std::invalid_argument("mean_ssim: images must be at least 11 x 11 (the Gaussian window)");
  torch::NoGradGuard no_grad;
  const auto options = torch::TensorOptions().dtype(torch::kFloat64);
  const auto g = torch::exp(-(torch::arange(11, options) - 5).pow(2) / (2 * 1.5 * 1.5));
  const auto window = (g / g.sum()).unsqueeze(1).mm((g / g.sum()).unsqueeze(0)).view({1, 1, 11, 11});
  // [B, H, W, C] -> [B C, 1, H, W]: every channel on its own.
  auto planes = [](const torch::Tensor& x) {
    return x.to(torch::kFloat64).permute({0, 3, 1, 2}).reshape({-1, 1, x.size(1), x.size(2)});
  };
  const auto x = planes(predicted), y = planes(truth);
  auto blur = [&](const torch::Tensor& t) { return torch::conv2d(t, window); };
  const auto mx = blur(x), my = blur(y);
  const auto sxx = blur(x * x) - mx * mx, syy = blur(y * y) - my * my, sxy = blur(x * y) - mx * my;
  const double c1 = std::pow(0.01 * 255, 2), c2 = std::pow(0.03 * 255, 2);
  const auto ssim = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2));
  return ssim.mean().item<double>();
}

models::VideoState video_state_at(const VideoFrames& frames, const torch::Tensor& latents, const torch::Tensor& index) {
  const auto device = latents.device();
  return {latents.index_select(0, index.to(device)), frames.proprio.index_select(0, index).to(device),
          frames.tokens.defined() ? frames.tokens.index_select(0, index).to(device) : torch::Tensor()};
}

OpenLoopQuality open_loop_quality(models::VideoWorldModel& model, const VideoFrames& frames,
                                  const torch::Tensor& latents, const std::vector<int64_t>& starts,
                                  const std::vector<int64_t>& horizons, uint64_t seed) {
  if (starts.empty()) throw std::invalid_argument("open_loop_quality: no windows to score");
  if (horizons.empty()) throw std::invalid_argument("open_loop_quality: no horizons");
  c10::InferenceMode guard;
  const bool was_training = model->is_training();
  model->eval();
  const auto device = latents.device();
  const auto index = torch::tensor(starts, torch::kLong);
  const int64_t streams = model->options().streams();
  auto generator = at::detail::createCPUGenerator(seed);
  const auto proprio_std = frames.proprio.std(0).clamp_min(1e-4);

  models::VideoState state = video_state_at(frames, latents, index);
  const auto decoded_current = model->decode(state.latents);
  std::vector<torch::Tensor> current(streams);
  for (int64_t k = 0; k < streams; ++k) current[k] = frames.images[k].index_select(0, index);

  OpenLoopQuality quality;
  quality.streams.resize(static_cast<size_t>(streams));
  quality.windows = static_cast<int64_t>(starts.size());
  const int64_t longest = *std::max_element(horizons.begin(), horizons.end());
  for (int64_t h = 1; h <= longest; ++h) {
    const auto step_index = index + (h - 1);
    state = model->sample_next(state, frames.actions.index_select(0, step_index).to(device), 1, generator);
    if (std::find(horizons.begin(), horizons.end(), h) == horizons.end()) continue;
    const auto target_index = index + h;
    const auto decoded = model->decode(state.latents);
    for (int64_t k = 0; k < streams; ++k) {
      const auto truth = frames.images[k].index_select(0, target_index);
      const auto predicted = models::predicted_frames(current[k], decoded_current[k].cpu(), decoded[k].cpu());
      auto& q = quality.streams[static_cast<size_t>(k)];
      q.psnr[h] = mean_psnr(predicted, truth);
      q.ssim[h] = mean_ssim(predicted, truth);
      q.copy_psnr[h] = mean_psnr(current[k], truth);
      q.copy_ssim[h] = mean_ssim(current[k], truth);
    }
    const auto true_proprio = frames.proprio.index_select(0, target_index);
    const auto start_proprio = frames.proprio.index_select(0, index);
    quality.proprio_mse[h] = ((state.proprio.cpu() - true_proprio) / proprio_std).pow(2).mean().item<double>();
    quality.copy_proprio_mse[h] = ((start_proprio - true_proprio) / proprio_std).pow(2).mean().item<double>();
  }
  if (was_training) model->train();
  return quality;
}

}  // namespace qwm
