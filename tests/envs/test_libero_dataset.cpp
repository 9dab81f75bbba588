// LIBERO-layout HDF5 (the pixel tasks' demonstrations): our writer and reader round-trip, single
// frames read lazily equal the whole-demo read, files in the "opengl" convention are flipped
// upright, bad input gives one-line errors, and h5py reads what we write / we read what h5py
// wrote the way LIBERO's create_dataset.py does.
#include <H5Cpp.h>
#include <gtest/gtest.h>

#include "test_dataset_files.h"
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>

#include "envs/dataset/libero_dataset.h"

namespace qwm::envs::dataset {
namespace {

using testing::file_exists;
using testing::python_with_h5py;
using testing::script;
using testing::temp_path;

template <typename Call>
std::string invalid_argument_of(Call&& call) {
  try {
    call();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "no invalid_argument";
}

// Non-square on purpose, so that a height / width swap is caught.
constexpr size_t kHeight = 64, kWidth = 72;

// A row gradient (so a vertical flip shows) that also encodes the frame, column and demo.
uint8_t agentview_pixel(size_t t, size_t r, size_t c, size_t ch, size_t offset) {
  const size_t values[3] = {r * 4, c * 3, offset + t};
  return static_cast<uint8_t>(values[ch]);
}

LiberoDemo make_demo(size_t n, size_t offset, size_t height = kHeight, size_t width = kWidth) {
  LiberoDemo demo;
  std::vector<double> actions, states, gripper, joints, ee_pos, ee_ori, ee_states;
  for (size_t t = 0; t < n; ++t) {
    for (int j = 0; j < 7; ++j) actions.push_back(-1.0 + j / 3.0 - (t % 2) * 0.01 * (j > 0));
    for (int k = 0; k < 10; ++k) states.push_back(offset + t + k / 100.0);
    gripper.insert(gripper.end(), {0.04 - t * 0.001, -0.04 + t * 0.001});
    for (int j = 0; j < 7; ++j) joints.push_back(t + j / 10.0);
    const std::vector<double> pos = {0.1 * t, -0.2, 1.0 + offset / 100.0};
    const std::vector<double> ori = {0.0, 0.0, M_PI / 2};  // quaternion (0, 0, sin 45, cos 45)
    ee_pos.insert(ee_pos.end(), pos.begin(), pos.end());
    ee_ori.insert(ee_ori.end(), ori.begin(), ori.end());
    ee_states.insert(ee_states.end(), pos.begin(), pos.end());
    ee_states.insert(ee_states.end(), ori.begin(), ori.end());
  }
  demo.actions = Array::float64({n, 7}, actions);
  demo.states = Array::float64({n, 10}, states);
  demo.obs["gripper_states"] = Array::float64({n, 2}, gripper);
  demo.obs["joint_states"] = Array::float64({n, 7}, joints);
  demo.obs["ee_pos"] = Array::float64({n, 3}, ee_pos);
  demo.obs["ee_ori"] = Array::float64({n, 3}, ee_ori);
  demo.obs["ee_states"] = Array::float64({n, 6}, ee_states);
  std::vector<uint8_t> agentview, eye;
  for (size_t t = 0; t < n; ++t) {
    for (size_t r = 0; r < height; ++r) {
      for (size_t c = 0; c < width; ++c) {
        for (size_t ch = 0; ch < 3; ++ch) {
          agentview.push_back(agentview_pixel(t, r, c, ch, offset));
          eye.push_back(static_cast<uint8_t>(255 - agentview_pixel(t, r, c, ch, offset)));
        }
      }
    }
  }
  demo.obs["agentview_rgb"] = Array::uint8({n, height, width, 3}, agentview);
  demo.obs["eye_in_hand_rgb"] = Array::uint8({n, height, width, 3}, eye);
  demo.rewards.assign(n, 0.0);
  demo.rewards.back() = 1.0;
  demo.dones.assign(n, 0);
  demo.dones.back() = 1;
  demo.model_file = "<mujoco model=\"kitchen\"/>";
  return demo;
}

LiberoMeta make_meta() {
  LiberoMeta meta;
  meta.env_name = "KITCHEN_SCENE5_close_the_top_drawer_of_the_cabinet";
  meta.problem_info = {"libero_kitchen_tabletop_manipulation", "robosuite",
                       "close the top drawer of the cabinet"};
  meta.bddl_file_name = "libero_90/KITCHEN_SCENE5_close_the_top_drawer_of_the_cabinet.bddl";
  meta.bddl_file_content = "(define (problem LIBERO_Kitchen_Tabletop_Manipulation)\n ...)\n";
  return meta;
}

std::string write_libero_file(const std::string& name) {
  const std::string path = temp_path(name);
  LiberoWriter writer(path, make_meta());
  EXPECT_EQ(writer.write_demo(make_demo(3, 0)), "demo_0");
  EXPECT_EQ(writer.write_demo(make_demo(2, 10)), "demo_1");
  EXPECT_FALSE(file_exists(path)) << "the final name appears only at commit";
  writer.commit();
  EXPECT_TRUE(file_exists(path));
  EXPECT_FALSE(file_exists(path + ".partial"));
  return path;
}

TEST(LiberoDataset, WriteThenReadRoundTrip) {
  const std::string path = write_libero_file("libero_roundtrip.hdf5");
  const LiberoReader reader(path);
  EXPECT_EQ(reader.demo_names(), (std::vector<std::string>{"demo_0", "demo_1"}));
  const LiberoFileInfo& info = reader.info();
  EXPECT_EQ(info.meta.env_name, make_meta().env_name);
  EXPECT_EQ(info.meta.problem_info.problem_name, "libero_kitchen_tabletop_manipulation");
  EXPECT_EQ(info.meta.problem_info.domain_name, "robosuite");
  EXPECT_EQ(reader.instruction(), "close the top drawer of the cabinet");
  EXPECT_EQ(info.meta.bddl_file_content, make_meta().bddl_file_content);
  EXPECT_EQ(info.image_convention, "opencv");
  EXPECT_FALSE(reader.flips_images());
  EXPECT_EQ(info.tag, "libero-v1");
  EXPECT_EQ(info.num_demos, 2u);
  EXPECT_EQ(info.total, 5u);
  const auto env_args = nlohmann::json::parse(info.meta.env_args_json);
  EXPECT_EQ(env_args["type"], 1);
  EXPECT_EQ(env_args["problem_name"], "libero_kitchen_tabletop_manipulation");
  EXPECT_EQ(env_args["bddl_file"], make_meta().bddl_file_name);
  EXPECT_TRUE(env_args["env_kwargs"].is_object());

  const LiberoDemo original = make_demo(3, 0);
  const LiberoDemo demo = reader.read_demo("demo_0");
  EXPECT_EQ(demo.num_samples(), 3u);
  EXPECT_EQ(demo.model_file, original.model_file);
  EXPECT_EQ(demo.actions.f64, original.actions.f64);
  EXPECT_EQ(demo.states.shape, (std::vector<size_t>{3, 10}));
  EXPECT_EQ(demo.states.f64, original.states.f64);
  EXPECT_EQ(demo.init_state, original.states.row(0));
  EXPECT_EQ(demo.rewards, original.rewards);
  EXPECT_EQ(demo.dones, original.dones);
  ASSERT_EQ(demo.obs.size(), 7u);
  for (const auto& [key, array] : original.obs) {
    ASSERT_EQ(demo.obs.count(key), 1u) << key;
    EXPECT_EQ(demo.obs.at(key).shape, array.shape) << key;
    EXPECT_EQ(demo.obs.at(key).type, array.type) << key;
    EXPECT_EQ(demo.obs.at(key).u8, array.u8) << key;
    EXPECT_EQ(demo.obs.at(key).f64, array.f64) << key;
  }
  // robot_states filled by the writer: gripper (2), ee_pos (3), quat(ee_ori) x y z w (4).
  ASSERT_EQ(demo.robot_states.shape, (std::vector<size_t>{3, 9}));
  const auto row = demo.robot_states.row(2);
  EXPECT_DOUBLE_EQ(row[0], 0.038);
  EXPECT_DOUBLE_EQ(row[2], 0.2);
  EXPECT_NEAR(row[7], std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(row[8], std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(row[5] + row[6], 0.0, 1e-12);

  const DemoInfo demo_info = reader.demo_info("demo_1");
  EXPECT_EQ(demo_info.num_samples, 2u);
  EXPECT_EQ(demo_info.dtypes.at("dones"), "uint8");
  EXPECT_EQ(demo_info.dtypes.at("rewards"), "uint8");
  EXPECT_EQ(demo_info.datasets.at("obs/eye_in_hand_rgb"),
            (std::vector<size_t>{2, kHeight, kWidth, 3}));
  for (const auto& [key, shape] : demo_info.datasets) {
    EXPECT_NE(key.rfind("next_obs", 0), 0u) << "LIBERO files have no next_obs: " << key;
  }

  // The generic reader opens the file too, and tells its layout.
  const DatasetReader generic(path);
  EXPECT_EQ(detect_layout(generic), Layout::Libero);
  EXPECT_EQ(detect_layout(path), Layout::Libero);
  EXPECT_EQ(libero_instruction(generic), "close the top drawer of the cabinet");
  EXPECT_NO_THROW(require_layout(generic, Layout::Libero, "libero_28"));
  EXPECT_EQ(generic.read_demo("demo_1").dones, (std::vector<int64_t>{0, 1}));  // uint8 on disk

  // Only the low-dim keys, leaving the images on disk.
  ReadOptions low_dim;
  for (const auto& [key, dim] : libero_low_dim_keys()) low_dim.obs_keys.push_back(key);
  EXPECT_EQ(reader.read_demo("demo_0", low_dim).obs.size(), 5u);
}

TEST(LiberoDataset, SingleFrameReadsEqualTheWholeDemoRead) {
  const std::string path = write_libero_file("libero_lazy.hdf5");
  const LiberoReader reader(path);
  const LiberoDemo demo = reader.read_demo("demo_0");
  const size_t frame_size = kHeight * kWidth * 3;
  for (const auto& key : libero_image_keys()) {
    const auto& whole = demo.obs.at(key).u8;
    for (size_t t = 0; t < 3; ++t) {
      const Array frame = reader.read_frame("demo_0", key, t);
      EXPECT_EQ(frame.shape, (std::vector<size_t>{kHeight, kWidth, 3}));
      EXPECT_TRUE(std::equal(frame.u8.begin(), frame.u8.end(), whole.begin() + t * frame_size))
          << key << " frame " << t;
      ASSERT_EQ(frame.u8.size(), frame_size);
    }
    const Array range = reader.read_frames("demo_0", key, 1, 3);
    EXPECT_EQ(range.shape, (std::vector<size_t>{2, kHeight, kWidth, 3}));
    EXPECT_EQ(range.u8, std::vector<uint8_t>(whole.begin() + frame_size, whole.end()));
    EXPECT_EQ(reader.read_frames("demo_0", key, 2, 2).rows(), 0u);
    EXPECT_THROW(reader.read_frames("demo_0", key, 2, 4), std::out_of_range);
    EXPECT_THROW(reader.read_frame("demo_0", key, 3), std::out_of_range);
  }
  EXPECT_EQ(reader.read_array("demo_0", "obs/agentview_rgb").u8, demo.obs.at("agentview_rgb").u8);
  // The generic reader's row ranges work for low-dim datasets too.
  const DatasetReader generic(path);
  EXPECT_EQ(generic.read_rows("demo_0", "actions", 2, 3).f64, demo.actions.row(2));
}

// Rewrites every image of `path` upside down and marks the file "opengl", as LIBERO stores them.
void make_opengl(const std::string& path) {
  H5::H5File file(path, H5F_ACC_RDWR);
  H5::Group data = file.openGroup("data");
  data.removeAttr("macros_image_convention");
  H5::StrType type(H5::PredType::C_S1, H5T_VARIABLE);
  data.createAttribute("macros_image_convention", type, H5::DataSpace(H5S_SCALAR))
      .write(type, std::string("opengl"));
  for (const char* demo : {"demo_0", "demo_1"}) {
    for (const auto& key : libero_image_keys()) {
      H5::DataSet ds = data.openDataSet(std::string(demo) + "/obs/" + key);
      hsize_t dims[4];
      ds.getSpace().getSimpleExtentDims(dims);
      Array image = Array::uint8({size_t(dims[0]), size_t(dims[1]), size_t(dims[2]), size_t(dims[3])}, {});
      image.u8.resize(image.element_count());
      ds.read(image.u8.data(), H5::PredType::NATIVE_UINT8);
      flip_image_rows(image);
      ds.write(image.u8.data(), H5::PredType::NATIVE_UINT8);
    }
  }
}

TEST(LiberoDataset, OpenglFilesAreReadUpright) {
  const std::string path = write_libero_file("libero_opengl.hdf5");
  make_opengl(path);
  const LiberoReader reader(path);
  EXPECT_EQ(reader.info().image_convention, "opengl");
  EXPECT_TRUE(reader.flips_images());
  const LiberoDemo original = make_demo(2, 10);
  const LiberoDemo demo = reader.read_demo("demo_1");
  for (const auto& key : libero_image_keys()) {
    EXPECT_EQ(demo.obs.at(key).u8, original.obs.at(key).u8) << key;
    EXPECT_EQ(reader.read_array("demo_1", "obs/" + key).u8, original.obs.at(key).u8) << key;
  }
  const Array frame = reader.read_frame("demo_1", "agentview_rgb", 1);
  // Row 0 is the top: the gradient value 0 (row * 4), as written upright.
  EXPECT_EQ(int(frame.u8[0]), 0);
  EXPECT_EQ(int(frame.u8[(kHeight - 1) * kWidth * 3]), int(kHeight - 1) * 4);
  EXPECT_EQ(int(frame.u8[(5 * kWidth + 7) * 3 + 1]), 7 * 3);  // column unchanged
  EXPECT_EQ(int(frame.u8[2]), 11);                             // offset 10 + t 1
  // On disk the top row holds the bottom of the picture: the test really flipped something.
  const Array stored = DatasetReader(path).read_rows("demo_1", "obs/agentview_rgb", 1, 2);
  EXPECT_EQ(int(stored.u8[0]), int(kHeight - 1) * 4);
  // Low-dim data is untouched by the convention.
  EXPECT_EQ(demo.obs.at("ee_pos").f64, original.obs.at("ee_pos").f64);
}

// A file whose demos disagree (demo_1's agentview stream replaced by smaller images, as a damaged
// or merged file has it) is refused at open by both readers, naming the demo, the key and both
// shapes: nothing downstream resizes it or trains on it.
TEST(LiberoDataset, DemosThatDisagreeAreRefusedAtOpen) {
  const std::string path = write_libero_file("disagreeing_demos.hdf5");
  {
    H5::H5File file(path, H5F_ACC_RDWR);
    H5::Group obs = file.openGroup("data/demo_1/obs");
    obs.unlink("agentview_rgb");
    const hsize_t dims[4] = {2, 16, 16, 3};
    const std::vector<uint8_t> pixels(2 * 16 * 16 * 3, 7);
    obs.createDataSet("agentview_rgb", H5::PredType::NATIVE_UINT8, H5::DataSpace(4, dims))
        .write(pixels.data(), H5::PredType::NATIVE_UINT8);
  }
  for (int reader = 0; reader < 2; ++reader) {
    try {
      if (reader == 0) LiberoReader{path};
      else DatasetReader{path};
      ADD_FAILURE() << "reader " << reader << " opened a file whose demos disagree";
    } catch (const std::invalid_argument& e) {
      const std::string what = e.what();
      for (const char* part : {"data/demo_1/obs/agentview_rgb is uint8 [T, 16, 16, 3]",
                               "data/demo_0/obs/agentview_rgb is uint8 [T, 64, 72, 3]", "disagree"})
        EXPECT_NE(what.find(part), std::string::npos) << what;
      EXPECT_EQ(what.find('\n'), std::string::npos) << what;
    }
  }
  std::remove(path.c_str());
}

TEST(LiberoDataset, WriterRejectsBadDemosWithOneLineErrors) {
  const std::string path = temp_path("libero_bad.hdf5");
  {
    LiberoWriter writer(path, make_meta());
    writer.write_demo(make_demo(3, 0));
    auto expect_error = [&](const LiberoDemo& demo, const std::vector<std::string>& words) {
      const std::string m = invalid_argument_of([&] { writer.write_demo(demo); });
      for (const auto& word : words) EXPECT_NE(m.find(word), std::string::npos) << m;
      EXPECT_EQ(m.find('\n'), std::string::npos) << "one line: " << m;
    };
    // An image of another size than the file's (both keys, then one key).
    expect_error(make_demo(2, 0, kHeight, 48), {"agentview_rgb", "64 x 48", "64 x 72"});
    LiberoDemo bad = make_demo(2, 0);
    bad.obs["eye_in_hand_rgb"] = make_demo(2, 0, 128, 128).obs.at("eye_in_hand_rgb");
    expect_error(bad, {"eye_in_hand_rgb", "128 x 128", "64 x 72"});
    bad = make_demo(2, 0);
    bad.obs.erase("joint_states");
    expect_error(bad, {"demo_1", "joint_states", "agentview_rgb, ee_ori"});
    bad = make_demo(2, 0);
    bad.obs.erase("agentview_rgb");
    expect_error(bad, {"agentview_rgb"});
    bad = make_demo(2, 0);
    bad.obs["agentview_rgb"] = Array::uint8({2, kHeight, kWidth, 4},
                                            std::vector<uint8_t>(2 * kHeight * kWidth * 4));
    expect_error(bad, {"agentview_rgb", "[T, H, W, 3]", "[2, 64, 72, 4]"});
    bad = make_demo(2, 0);
    bad.obs["ee_pos"] = Array::float64({2, 4}, std::vector<double>(8));
    expect_error(bad, {"ee_pos", "[T, 3]"});
    bad = make_demo(2, 0);
    bad.obs["ee_states"].shape[0] = 1;
    expect_error(bad, {"ee_states"});
    bad = make_demo(2, 0);
    bad.actions.f64[3] = -1.5;
    expect_error(bad, {"[-1, 1]"});
    bad = make_demo(2, 0);
    bad.actions = Array::float64({2, 6}, std::vector<double>(12));
    expect_error(bad, {"actions", "[N, 7]"});
    bad = make_demo(2, 0);
    bad.dones[0] = 1;
    expect_error(bad, {"dones", "last step"});
    bad = make_demo(2, 0);
    bad.dones.back() = 0;
    expect_error(bad, {"dones", "last step"});
    bad = make_demo(2, 0);
    bad.rewards[0] = 0.5;
    expect_error(bad, {"rewards", "0 or 1"});
    bad = make_demo(2, 0);
    bad.robot_states = Array::float64({2, 8}, std::vector<double>(16));
    expect_error(bad, {"robot_states", "[T, 9]"});
    bad = make_demo(2, 0);
    bad.states = Array::float64({3, 10}, std::vector<double>(30));
    expect_error(bad, {"states", "[3, 10]"});
    bad = make_demo(2, 0);
    bad.name = "demo_0";
    expect_error(bad, {"demo_0", "already written"});
    EXPECT_EQ(writer.write_demo(make_demo(2, 0)), "demo_1") << "still usable after the errors";
    EXPECT_TRUE(file_exists(path + ".partial"));
  }  // no commit: as if the collector crashed
  EXPECT_FALSE(file_exists(path));
  EXPECT_FALSE(file_exists(path + ".partial"));

  WriteOptions raw;
  raw.image_gzip_level = 0;
  EXPECT_THROW(LiberoWriter(path, make_meta(), raw), std::invalid_argument);
  LiberoMeta meta = make_meta();
  meta.env_args_json = "not json";
  EXPECT_THROW(LiberoWriter(path, meta), std::invalid_argument);
  EXPECT_THROW(LiberoWriter("/nonexistent-folder/x.hdf5", make_meta()), std::runtime_error);
}

// A Robomimic low-dim file (as qwm collect writes for the state tasks).
std::string write_robomimic_file(const std::string& name) {
  const std::string path = temp_path(name);
  DatasetWriter writer(path, R"({"env_name": "Lift", "type": 1})");
  Demo demo;
  demo.actions = Array::float64({2, 7}, std::vector<double>(14, 0.5));
  demo.states = Array::float64({2, 3}, std::vector<double>(6, 1.0));
  demo.rewards = {0, 1};
  demo.dones = {0, 1};
  demo.obs["object"] = Array::float64({2, 10}, std::vector<double>(20, 0.1));
  demo.next_obs["object"] = demo.obs["object"];
  writer.write_demo(demo);
  writer.commit();
  return path;
}

TEST(LiberoDataset, AFileOfTheOtherLayoutIsAOneLineError) {
  const std::string robomimic = write_robomimic_file("libero_robomimic.hdf5");
  EXPECT_EQ(detect_layout(robomimic), Layout::Robomimic);
  EXPECT_NO_THROW(require_layout(robomimic, Layout::Robomimic, "lift"));
  std::string m = invalid_argument_of([&] { require_layout(robomimic, Layout::Libero, "libero_28"); });
  EXPECT_EQ(m, "'" + robomimic + "' is a robomimic low-dim file, but task libero_28 needs a LIBERO "
               "pixel file (obs/agentview_rgb, obs/eye_in_hand_rgb, data attr problem_info)");
  m = invalid_argument_of([&] { LiberoReader reader(robomimic); });
  EXPECT_NE(m.find("is a robomimic low-dim file"), std::string::npos) << m;
  EXPECT_EQ(m.find('\n'), std::string::npos) << m;

  const std::string libero = write_libero_file("libero_given_as_robomimic.hdf5");
  m = invalid_argument_of([&] { require_layout(libero, Layout::Robomimic, "lift"); });
  EXPECT_NE(m.find("is a LIBERO pixel file (\"close the top drawer of the cabinet\"), but task "
                   "lift needs a robomimic low-dim file"),
            std::string::npos)
      << m;
  EXPECT_EQ(std::string(layout_name(Layout::Libero)), "libero");
  EXPECT_EQ(std::string(layout_name(Layout::Robomimic)), "robomimic");
}

TEST(LiberoDataset, MissingFileKeyOrDemoIsAClearError) {
  const std::string text = temp_path("libero_not_hdf5.hdf5");
  std::ofstream(text) << "this is not an HDF5 file\n";
  for (auto open : {+[](const std::string& p) { LiberoReader r(p); },
                    +[](const std::string& p) { detect_layout(p); }}) {
    try {
      open(text);
      ADD_FAILURE() << "no error for a text file";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("not an HDF5 file"), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(LiberoReader(temp_path("libero_missing.hdf5")), std::runtime_error);

  const std::string path = write_libero_file("libero_keys.hdf5");
  const LiberoReader reader(path);
  std::string m = invalid_argument_of([&] { reader.read_frame("demo_0", "wrist_rgb", 0); });
  EXPECT_NE(m.find("obs/wrist_rgb"), std::string::npos) << m;
  EXPECT_NE(m.find("agentview_rgb, ee_ori"), std::string::npos) << m;
  m = invalid_argument_of([&] { reader.read_frames("demo_0", "ee_pos", 0, 1); });
  EXPECT_NE(m.find("not an image"), std::string::npos) << m;
  ReadOptions options;
  options.obs_keys = {"agentview_image"};  // Robomimic's name, not LIBERO's
  m = invalid_argument_of([&] { reader.read_demo("demo_0", options); });
  EXPECT_NE(m.find("agentview_image"), std::string::npos) << m;
  EXPECT_NE(m.find("agentview_rgb"), std::string::npos) << m;
  m = invalid_argument_of([&] { reader.read_demo("demo_7"); });
  EXPECT_NE(m.find("demo_0, demo_1"), std::string::npos) << m;
}

TEST(LiberoDataset, H5pyReadsAFileOurWriterWrote) {
  const std::string python = python_with_h5py();
  ASSERT_FALSE(python.empty()) << "no python3 with h5py (Debian python3-h5py; run tools/setup)";
  const std::string path = write_libero_file("libero_for_h5py.hdf5");
  const std::string command = python + " " + script("test_libero_check_written.py") + " " + path;
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
}

TEST(LiberoDataset, ReadsAFileWrittenByH5pyInLiberosLayout) {
  const std::string python = python_with_h5py();
  ASSERT_FALSE(python.empty()) << "no python3 with h5py (Debian python3-h5py; run tools/setup)";
  const std::string path = temp_path("libero_h5py_fixture.hdf5");
  const std::string command = python + " " + script("test_libero_fixture.py") + " " + path;
  ASSERT_EQ(std::system(command.c_str()), 0) << command;

  // The fixture's formulas (test_libero_fixture.py): 3 demos of lengths 4, 2, 3, images
  // 64 x 80 stored upside down ("opengl"); upright pixel (t, r, c) = (r * 3, c * 2, 10 * i + t).
  const LiberoReader reader(path);
  EXPECT_EQ(reader.demo_names(), (std::vector<std::string>{"demo_0", "demo_1", "demo_2"}));
  EXPECT_EQ(reader.instruction(), "put the black bowl in the top drawer of the cabinet");
  EXPECT_EQ(reader.info().meta.env_name, "Libero_Kitchen_Tabletop_Manipulation");
  EXPECT_EQ(reader.info().image_convention, "opengl");
  EXPECT_EQ(reader.info().tag, "") << "LIBERO's create_dataset.py writes no tag";
  EXPECT_EQ(reader.info().num_demos, 3u);
  EXPECT_EQ(reader.info().total, 9u);
  EXPECT_EQ(detect_layout(path), Layout::Libero);
  const size_t i = 2, n = 3, h = 64, w = 80;
  const LiberoDemo demo = reader.read_demo("demo_2");
  ASSERT_EQ(demo.num_samples(), n);
  const Array& image = demo.obs.at("agentview_rgb");
  ASSERT_EQ(image.shape, (std::vector<size_t>{n, h, w, 3}));
  for (size_t t = 0; t < n; ++t) {
    for (size_t r : {size_t{0}, size_t{17}, h - 1}) {
      for (size_t c : {size_t{0}, size_t{33}, w - 1}) {
        const size_t at = ((t * h + r) * w + c) * 3;
        EXPECT_EQ(int(image.u8[at]), int(r * 3)) << t << " " << r << " " << c;
        EXPECT_EQ(int(image.u8[at + 1]), int(c * 2));
        EXPECT_EQ(int(image.u8[at + 2]), int(10 * i + t));
      }
    }
  }
  const Array frame = reader.read_frame("demo_2", "eye_in_hand_rgb", 1);
  EXPECT_EQ(int(frame.u8[0]), 255);  // upright top row: 255 - r * 3 at r = 0
  EXPECT_EQ(int(frame.u8[(h - 1) * w * 3]), 255 - int(h - 1) * 3);
  EXPECT_EQ(demo.dones, (std::vector<int64_t>{0, 0, 1}));
  EXPECT_EQ(demo.rewards, (std::vector<double>{0, 0, 1}));
  EXPECT_EQ(demo.obs.at("joint_states").shape, (std::vector<size_t>{n, 7}));
  EXPECT_DOUBLE_EQ(demo.obs.at("joint_states").f64[1 * 7 + 3], i + 0.1 * 1 + 0.03);
  EXPECT_EQ(demo.obs.at("ee_states").row(2), (std::vector<double>{2.0, 0.5, 1.0, 0.0, 0.0, 0.25}));
  EXPECT_EQ(demo.robot_states.shape, (std::vector<size_t>{n, 9}));
  EXPECT_EQ(demo.states.shape, (std::vector<size_t>{n, 20}));
  EXPECT_EQ(demo.init_state, demo.states.row(0));
  EXPECT_DOUBLE_EQ(demo.actions.f64[2 * 7 + 6], 1.0);
  EXPECT_EQ(demo.model_file.rfind("<mujoco", 0), 0u);
}

}  // namespace
}  // namespace qwm::envs::dataset
