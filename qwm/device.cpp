#include "qwm/device.h"

#include <fmt/format.h>
#include <torch/cuda.h>

#include <cstdlib>
#include <regex>
#include <stdexcept>

namespace qwm {
namespace {

std::string& override_name() {
  static std::string name;
  return name;
}

}  // namespace

bool is_device_name(const std::string& name) {
  static const std::regex spelling("cpu|cuda(:[0-9]{1,3})?");
  return std::regex_match(name, spelling);
}

c10::Device parse_device(const std::string& name) {
  if (!is_device_name(name)) throw std::invalid_argument(fmt::format("device '{}': use cpu, cuda or cuda:N", name));
  if (name == "cpu") return c10::Device(c10::kCPU);
  int index = 0;
  if (name == "cuda") {
    const char* local_rank = std::getenv("LOCAL_RANK");
    if (local_rank != nullptr && *local_rank != '\0') index = std::atoi(local_rank);
  } else {
    index = std::stoi(name.substr(5));
  }
  const auto count = static_cast<int>(torch::cuda::device_count());
  if (index >= count)
    throw std::runtime_error(count == 0 ? fmt::format("device {}: this LibTorch build or machine has no CUDA device; "
                                                      "use cpu", name)
                                        : fmt::format("device {} is cuda:{}, but this machine has {} CUDA device(s)",
                                                      name, index, count));
  return c10::Device(c10::kCUDA, static_cast<c10::DeviceIndex>(index));
}

void set_device_override(const std::string& name) {
  if (!name.empty() && !is_device_name(name))
    throw std::invalid_argument(fmt::format("--device '{}': use cpu, cuda or cuda:N", name));
  override_name() = name;
}

const std::string& device_override() { return override_name(); }

}  // namespace qwm
