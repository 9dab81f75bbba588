#pragma once
// Fixture for env tests: every MuJoCo warning becomes a test failure, and MuJoCo errors are
// C++ exceptions (the library's hook), never exit().
#include <gtest/gtest.h>

#include "envs/mujoco_util.h"

namespace qwm::envs::testing {

class MujocoStrictTest : public ::testing::Test {
 protected:
  void SetUp() override {
    install_mujoco_handlers();
    previous_warning_ = mju_user_warning;
    mju_user_warning = fail_on_warning;
  }
  void TearDown() override { mju_user_warning = previous_warning_; }

 private:
  static void fail_on_warning(const char* message) {
    record_mujoco_warning(message);
    ADD_FAILURE() << "MuJoCo warning: " << message;
  }
  void (*previous_warning_)(const char*) = nullptr;
};

}  // namespace qwm::envs::testing
