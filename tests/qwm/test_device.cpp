// The device option (qwm/device.h): its spelling, and a CUDA device this machine lacks as a
// one-line error from the config through to the agent.
#include <gtest/gtest.h>
#include <torch/cuda.h>

#include "error_of.h"
#include "qwm/agent.h"
#include "qwm/device.h"
#include "qwm/run_config.h"

namespace qwm {
namespace {

using test_util::error_of;

TEST(Device, SpellingsAreCpuCudaAndCudaN) {
  for (const char* name : {"cpu", "cuda", "cuda:0", "cuda:7", "cuda:12"}) EXPECT_TRUE(is_device_name(name)) << name;
  for (const char* name : {"", "gpu", "CPU", "cuda:", "cuda:-1", "cuda:x", "cpu:0", " cpu", "cuda:1234"})
    EXPECT_FALSE(is_device_name(name)) << name;
  EXPECT_EQ(parse_device("cpu"), c10::Device(c10::kCPU));
  EXPECT_NE(error_of<std::invalid_argument>([] { parse_device("gpu"); }).find("use cpu, cuda or cuda:N"), std::string::npos);
}

TEST(Device, ACudaDeviceThisMachineLacksIsAClearError) {
  const int count = static_cast<int>(torch::cuda::device_count());
  const auto missing = "cuda:" + std::to_string(count);
  EXPECT_NE(error_of<std::runtime_error>([&] { parse_device(missing); }).find("CUDA device"), std::string::npos);
  // Through a config: the spelling is checked when it loads, the device when the agent is made.
  const std::string config = std::string(QWM_SOURCE_DIR) + "/configs/reach1d/rlpd.yaml";
  EXPECT_NE(error_of([&] { load_run_config({config}, {"device=gpu"}); }).find("device 'gpu'"), std::string::npos);
  const auto run = load_run_config({config}, {"device=" + missing});
  EXPECT_NE(error_of([&] { make_agent(run, 2, 1); }).find("CUDA device"), std::string::npos);
}

TEST(Device, TheProgramsDeviceReplacesTheConfigs) {
  const std::string config = std::string(QWM_SOURCE_DIR) + "/configs/reach1d/rlpd.yaml";
  set_device_override("cuda:3");
  const auto run = load_run_config({config}, {"device=cpu"});
  set_device_override("");
  EXPECT_EQ(run.device, "cuda:3");
  EXPECT_EQ(load_run_config({config}, {}).device, "cpu");
  EXPECT_THROW(set_device_override("tpu"), std::invalid_argument);
}

}  // namespace
}  // namespace qwm
