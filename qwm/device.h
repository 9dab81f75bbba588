#pragma once
// The torch device of a run: the config's `device` or the program's `--device` (docs/config.md):
// cpu, cuda or cuda:N. Plain cuda is cuda:LOCAL_RANK, so each process of a launch on one host
// (qwm launch, torchrun) takes its own GPU.
#include <c10/core/Device.h>

#include <string>

namespace qwm {

// Whether `name` is spelt as a device (cpu, cuda, cuda:N), whatever this machine has.
bool is_device_name(const std::string& name);
// The device; throws std::invalid_argument for another spelling and std::runtime_error when this
// LibTorch build or machine has no such CUDA device.
c10::Device parse_device(const std::string& name);

// `qwm --device D`: replaces the `device` of every config the program loads. Empty: none.
void set_device_override(const std::string& name);
const std::string& device_override();

}  // namespace qwm
