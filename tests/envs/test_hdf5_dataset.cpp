// Robomimic-layout HDF5: our writer and reader round-trip, h5py reads what we write, and we read
// a file that h5py wrote exactly the way Robomimic does.
#include <gtest/gtest.h>

#include "test_dataset_files.h"

#include <cstdio>
#include <cstdlib>
#include <unistd.h>
#include <fstream>
#include <nlohmann/json.hpp>

#include "envs/dataset/hdf5_dataset.h"

namespace qwm::envs::dataset {
namespace {

using testing::file_exists;
using testing::python_with_h5py;
using testing::script;
using testing::temp_path;

// A demo of n steps with values known by formula.
Demo make_demo(size_t n, double offset) {
  Demo demo;
  std::vector<double> actions;
  for (size_t t = 0; t < n; ++t) {
    for (int j = 0; j < 7; ++j) actions.push_back(-1.0 + j / 3.0);
  }
  demo.actions = Array::float64({n, 7}, actions);
  std::vector<double> states;
  for (size_t t = 0; t < n; ++t) {
    for (int k = 0; k < 4; ++k) states.push_back(offset + t + k / 10.0);
  }
  demo.states = Array::float64({n, 4}, states);
  demo.rewards.assign(n, 0.0);
  demo.rewards.back() = 1.0;
  demo.dones.assign(n, 0);
  demo.dones.back() = 1;
  std::vector<double> object, next_object;
  for (size_t t = 0; t < n; ++t) {
    object.push_back(offset + t);
    object.push_back(-1);
    next_object.push_back(offset + t + 1);
    next_object.push_back(-1);
  }
  demo.obs["object"] = Array::float64({n, 2}, object);
  demo.next_obs["object"] = Array::float64({n, 2}, next_object);
  std::vector<uint8_t> pixels;
  for (size_t t = 0; t < n; ++t) {
    for (int r = 0; r < 2; ++r) {
      for (int c = 0; c < 5; ++c) {
        pixels.insert(pixels.end(), {uint8_t(t), uint8_t(r), uint8_t(c)});
      }
    }
  }
  demo.obs["agentview_image"] = Array::uint8({n, 2, 5, 3}, pixels);
  demo.model_file = "<mujoco model=\"toy\"/>";
  return demo;
}

const char* kEnvArgs = R"({"env_name": "Lift", "type": 1, "env_type": "qwm", "env_kwargs": {}})";

std::string write_two_demo_file(const std::string& name) {
  const std::string path = temp_path(name);
  DatasetWriter writer(path, kEnvArgs);
  EXPECT_EQ(writer.write_demo(make_demo(3, 0.0)), "demo_0");
  Demo second = make_demo(2, 10.0);
  second.int_attrs["success"] = 0;
  EXPECT_EQ(writer.write_demo(second), "demo_1");
  writer.write_filter_key("train", {"demo_0"});
  writer.write_filter_key("valid", {"demo_1"});
  EXPECT_FALSE(file_exists(path)) << "the final name appears only at commit";
  writer.commit();
  EXPECT_TRUE(file_exists(path));
  EXPECT_FALSE(file_exists(path + ".partial"));
  return path;
}

TEST(Hdf5Dataset, WriteThenReadRoundTrip) {
  const std::string path = write_two_demo_file("hdf5_roundtrip.hdf5");
  DatasetReader reader(path);
  EXPECT_EQ(reader.demo_names(), (std::vector<std::string>{"demo_0", "demo_1"}));
  EXPECT_EQ(reader.total(), 5u);
  EXPECT_EQ(nlohmann::json::parse(reader.env_args_json())["env_name"], "Lift");
  EXPECT_EQ(reader.filter_keys(), (std::vector<std::string>{"train", "valid"}));
  EXPECT_EQ(reader.filter("valid"), (std::vector<std::string>{"demo_1"}));

  const Demo demo = reader.read_demo("demo_0");
  const Demo original = make_demo(3, 0.0);
  EXPECT_EQ(demo.num_samples(), 3u);
  EXPECT_EQ(demo.model_file, original.model_file);
  EXPECT_EQ(demo.actions.shape, (std::vector<size_t>{3, 7}));
  EXPECT_EQ(demo.actions.f64, original.actions.f64);
  EXPECT_EQ(demo.states.f64, original.states.f64);
  EXPECT_EQ(demo.rewards, original.rewards);
  EXPECT_EQ(demo.dones, original.dones);
  ASSERT_EQ(demo.obs.count("agentview_image"), 1u);
  EXPECT_TRUE(demo.obs.at("agentview_image").is_image());
  EXPECT_EQ(demo.obs.at("agentview_image").u8, original.obs.at("agentview_image").u8);
  EXPECT_EQ(demo.next_obs.at("object").row(2), (std::vector<double>{3.0, -1.0}));

  const Demo second = reader.read_demo("demo_1");
  EXPECT_EQ(second.int_attrs.at("success"), 0);
  const DemoInfo info = reader.demo_info("demo_1");
  EXPECT_EQ(info.num_samples, 2u);
  EXPECT_EQ(info.datasets.at("obs/agentview_image"), (std::vector<size_t>{2, 2, 5, 3}));
  EXPECT_EQ(info.dtypes.at("obs/agentview_image"), "uint8");
  EXPECT_EQ(info.dtypes.at("dones"), "int64");
  EXPECT_TRUE(info.has_model_file);
}

TEST(Hdf5Dataset, SelectedObservationKeysOnly) {
  const std::string path = write_two_demo_file("hdf5_select.hdf5");
  DatasetReader reader(path);
  ReadOptions options;
  options.obs_keys = {"object"};
  options.next_obs = false;
  const Demo demo = reader.read_demo("demo_0", options);
  EXPECT_EQ(demo.obs.size(), 1u);
  EXPECT_TRUE(demo.next_obs.empty());
}

TEST(Hdf5Dataset, MissingKeysAreNamedWithTheOnesThatExist) {
  const std::string path = write_two_demo_file("hdf5_missing.hdf5");
  DatasetReader reader(path);
  auto message_of = [](auto&& call) -> std::string {
    try {
      call();
    } catch (const std::invalid_argument& e) {
      return e.what();
    }
    return "no error";
  };
  std::string m = message_of([&] { reader.filter("10_demos"); });
  EXPECT_NE(m.find("10_demos"), std::string::npos) << m;
  EXPECT_NE(m.find("train, valid"), std::string::npos) << m;
  m = message_of([&] { reader.read_demo("demo_7"); });
  EXPECT_NE(m.find("demo_7"), std::string::npos) << m;
  EXPECT_NE(m.find("demo_0, demo_1"), std::string::npos) << m;
  ReadOptions options;
  options.obs_keys = {"robot0_eef_pos"};
  m = message_of([&] { reader.read_demo("demo_0", options); });
  EXPECT_NE(m.find("robot0_eef_pos"), std::string::npos) << m;
  EXPECT_NE(m.find("agentview_image, object"), std::string::npos) << m;
  m = message_of([&] { reader.read_array("demo_0", "obs/nope"); });
  EXPECT_NE(m.find("obs/nope"), std::string::npos) << m;
}

TEST(Hdf5Dataset, CorruptOrMissingFileIsAClearError) {
  const std::string text = temp_path("hdf5_not_hdf5.hdf5");
  std::ofstream(text) << "this is not an HDF5 file\n";
  try {
    DatasetReader reader(text);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("not an HDF5 file"), std::string::npos) << e.what();
  }
  EXPECT_THROW(DatasetReader(temp_path("hdf5_does_not_exist.hdf5")), std::runtime_error);

  // A real HDF5 file cut in half.
  const std::string whole = write_two_demo_file("hdf5_whole.hdf5");
  std::ifstream in(whole, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string truncated = temp_path("hdf5_truncated.hdf5");
  std::ofstream(truncated, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  EXPECT_THROW(
      {
        DatasetReader reader(truncated);
        for (const auto& name : reader.demo_names()) reader.read_demo(name);
      },
      std::runtime_error);
}

TEST(Hdf5Dataset, WriterRejectsBadDemosAndLeavesNoFileWithoutCommit) {
  const std::string path = temp_path("hdf5_uncommitted.hdf5");
  {
    DatasetWriter writer(path, kEnvArgs);
    Demo bad = make_demo(3, 0.0);
    bad.actions.f64[4] = 1.5;
    EXPECT_THROW(writer.write_demo(bad), std::invalid_argument);
    bad = make_demo(3, 0.0);
    bad.actions.f64[0] = std::nan("");
    EXPECT_THROW(writer.write_demo(bad), std::invalid_argument);
    bad = make_demo(3, 0.0);
    bad.rewards.pop_back();
    EXPECT_THROW(writer.write_demo(bad), std::invalid_argument);
    bad = make_demo(3, 0.0);
    bad.obs["object"].shape[0] = 2;
    EXPECT_THROW(writer.write_demo(bad), std::invalid_argument);
    writer.write_demo(make_demo(3, 0.0));
    EXPECT_THROW(writer.write_filter_key("train", {"demo_9"}), std::invalid_argument);
    EXPECT_TRUE(file_exists(path + ".partial"));
  }  // no commit: as if the collector crashed
  EXPECT_FALSE(file_exists(path));
  EXPECT_FALSE(file_exists(path + ".partial"));
  EXPECT_THROW(DatasetWriter("/nonexistent-folder/x.hdf5", kEnvArgs), std::runtime_error);
}

TEST(Hdf5Dataset, StandardFilterKeysSplitEveryDemoOnce) {
  std::vector<std::string> names;
  for (int i = 0; i < 20; ++i) names.push_back("demo_" + std::to_string(i));
  const auto keys = standard_filter_keys(names, 0.1, 7);
  EXPECT_EQ(keys.at("train").size(), 18u);
  EXPECT_EQ(keys.at("valid").size(), 2u);
  EXPECT_EQ(keys.at("20_percent").size(), 4u);
  std::vector<std::string> all = keys.at("train");
  all.insert(all.end(), keys.at("valid").begin(), keys.at("valid").end());
  std::sort(all.begin(), all.end());
  std::vector<std::string> expected = names;
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(all, expected);
  EXPECT_EQ(keys.at("20_percent_train").size() + keys.at("20_percent_valid").size(), 4u);
  EXPECT_EQ(standard_filter_keys(names, 0.1, 7), keys) << "same seed, same split";
}

TEST(Hdf5Dataset, ReadsAFileWrittenByH5pyInRobomimicsLayout) {
  const std::string python = python_with_h5py();
  ASSERT_FALSE(python.empty()) << "no python3 with h5py (Debian python3-h5py; run tools/setup)";
  const std::string path = temp_path("hdf5_robomimic_fixture.hdf5");
  const std::string command = python + " " + script("test_hdf5_robomimic_fixture.py") + " " + path;
  ASSERT_EQ(std::system(command.c_str()), 0) << command;

  DatasetReader reader(path);
  EXPECT_EQ(reader.demo_names(),
            (std::vector<std::string>{"demo_0", "demo_1", "demo_2", "demo_10"}));
  EXPECT_EQ(reader.total(), 14u);
  const auto env_args = nlohmann::json::parse(reader.env_args_json());
  EXPECT_EQ(env_args["env_name"], "Lift");
  EXPECT_EQ(env_args["env_kwargs"]["controller_configs"]["type"], "OSC_POSE");
  EXPECT_EQ(reader.filter_keys(),
            (std::vector<std::string>{"20_percent", "empty", "train", "valid", "vlen_key"}));
  EXPECT_EQ(reader.filter("train"), (std::vector<std::string>{"demo_0", "demo_10", "demo_2"}));
  EXPECT_EQ(reader.filter("vlen_key"), (std::vector<std::string>{"demo_2", "demo_0"}));
  EXPECT_TRUE(reader.filter("empty").empty());

  const int i = 10;
  const Demo demo = reader.read_demo("demo_10");
  ASSERT_EQ(demo.num_samples(), 2u);
  EXPECT_TRUE(demo.model_file.empty());
  for (size_t t = 0; t < 2; ++t) {
    for (size_t j = 0; j < 7; ++j) {
      EXPECT_DOUBLE_EQ(demo.actions.f64[t * 7 + j], ((i * 1000 + t) * 7 + j) % 200 / 100.0 - 1.0);
    }
    EXPECT_DOUBLE_EQ(demo.states.f64[t * 32 + 5], i + t / 100.0 + 5 / 10000.0);
    EXPECT_DOUBLE_EQ(demo.obs.at("object").f64[t * 10 + 3], i * 10 + t + 0.03);
    EXPECT_DOUBLE_EQ(demo.next_obs.at("object").f64[t * 10 + 3], i * 10 + t + 1.03);
  }
  EXPECT_EQ(demo.dones, (std::vector<int64_t>{0, 1}));
  EXPECT_EQ(demo.rewards, (std::vector<double>{0.0, 1.0}));
  EXPECT_EQ(demo.obs.size(), 12u);  // object, 10 robot keys, agentview_image
  EXPECT_EQ(demo.obs.at("robot0_joint_pos").shape, (std::vector<size_t>{2, 7}));
  const Array& image = demo.obs.at("agentview_image");
  ASSERT_TRUE(image.is_image());
  EXPECT_EQ(image.shape, (std::vector<size_t>{2, 4, 6, 3}));
  const size_t at = ((1 * 4 + 3) * 6 + 5) * 3;  // t = 1, row 3, col 5
  EXPECT_EQ(image.u8[at], 1);
  EXPECT_EQ(image.u8[at + 1], 3);
  EXPECT_EQ(image.u8[at + 2], 5);
  EXPECT_FALSE(reader.demo_info("demo_0").has_model_file);
  EXPECT_EQ(reader.demo_info("demo_2").num_samples, 4u);
}

TEST(Hdf5Dataset, H5pyReadsAFileOurWriterWrote) {
  const std::string python = python_with_h5py();
  ASSERT_FALSE(python.empty()) << "no python3 with h5py (Debian python3-h5py; run tools/setup)";
  const std::string path = write_two_demo_file("hdf5_for_h5py.hdf5");
  const std::string command = python + " " + script("test_hdf5_check_written.py") + " " + path;
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
}

}  // namespace
}  // namespace qwm::envs::dataset
