// TensorBoard event files (qwm/tensorboard.h, docs/training.md "TensorBoard"): CRC-32C and its mask,
// the TFRecord framing, the protobuf encoding of an Event, and a run's tb/ read back by Debian's
// python3-protobuf (tests/qwm/check_tensorboard.py) against its metrics.csv, resumed runs included.
#include "qwm/tensorboard.h"

#include <gtest/gtest.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "error_of.h"
#include "qwm/learning_curves.h"  // read_metrics
#include "qwm/pixel_trainer.h"
#include "qwm/run_folder.h"
#include "qwm/trainer.h"
#include "reach_toy_config.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

using tensorboard::crc32c;
using tensorboard::masked_crc32c;

std::string fresh_dir(const std::string& name) {
  const auto dir = fs::path(::testing::TempDir()) / "qwm_tensorboard" / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

std::vector<fs::path> event_files(const std::string& dir) {
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(dir))
    if (tensorboard::is_event_file(entry.path())) files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  return files;
}

std::vector<int64_t> steps_of(const fs::path& file) {
  std::vector<int64_t> steps;
  for (const auto& record : tensorboard::read_tfrecords(file.string()).records) steps.push_back(tensorboard::event_step(record));
  return steps;
}

void append_bytes(const fs::path& file, const std::string& bytes) {
  std::ofstream(file, std::ios::binary | std::ios::app) << bytes;
}

std::string python_with_protobuf() {
  for (const std::string python : {"/usr/bin/python3", "python3"})
    if (std::system((python + " -c 'import google.protobuf' > /dev/null 2>&1").c_str()) == 0) return python;
  return "";
}

// tests/qwm/check_tensorboard.py on a run folder: its output, which ends "tensorboard ok: ..." when
// tb/ holds exactly metrics.csv's rows.
std::string check_in_python(const std::string& run_dir, const std::string& arguments = "") {
  const std::string python = python_with_protobuf();
  if (python.empty()) return "no python3 with google.protobuf (Debian python3-protobuf; run tools/setup)";
  const std::string command = python + " " + QWM_SOURCE_DIR + "/tests/qwm/check_tensorboard.py " + run_dir + " " +
                              arguments + " 2>&1";
  std::string output;
  FILE* pipe = popen(command.c_str(), "r");
  char buffer[512];
  while (pipe && fgets(buffer, sizeof buffer, pipe)) output += buffer;
  if (pipe) pclose(pipe);
  return output;
}

TEST(Crc32c, GivesTheCheckValueOf123456789) { EXPECT_EQ(crc32c("123456789"), 0xE3069283u); }

TEST(Crc32c, GivesTheIscsiTestVectorsOfRfc3720) {  // RFC 3720, B.4: 32 bytes each
  std::string zeros(32, '\0'), ones(32, '\xFF'), ascending(32, '\0'), descending(32, '\0');
  for (int i = 0; i < 32; ++i) {
    ascending[i] = static_cast<char>(i);
    descending[i] = static_cast<char>(31 - i);
  }
  EXPECT_EQ(crc32c(zeros), 0x8A9136AAu);
  EXPECT_EQ(crc32c(ones), 0x62A8AB43u);
  EXPECT_EQ(crc32c(ascending), 0x46DD794Eu);
  EXPECT_EQ(crc32c(descending), 0x113FDB5Cu);
  EXPECT_EQ(crc32c(""), 0u);
}

TEST(Crc32c, TheMaskRotatesRightBy15AndAddsA282EAD8) {
  EXPECT_EQ(masked_crc32c("123456789"), 0xC78AB0E5u);  // ((0xE3069283 >> 15) | (0xE3069283 << 17)) + 0xa282ead8
  EXPECT_EQ(masked_crc32c(""), 0xA282EAD8u);
}

uint32_t u32_at(const std::string& bytes, size_t at) {
  uint32_t value = 0;
  for (int i = 0; i < 4; ++i) value |= static_cast<uint32_t>(static_cast<uint8_t>(bytes[at + i])) << (8 * i);
  return value;
}

TEST(TfRecord, IsLengthItsMaskedCrcDataAndTheDatasMaskedCrc) {
  const std::string record = tensorboard::tfrecord("abc");
  ASSERT_EQ(record.size(), 8u + 4 + 3 + 4);
  EXPECT_EQ(record.substr(0, 8), std::string("\x03\0\0\0\0\0\0\0", 8));  // uint64, little endian
  EXPECT_EQ(u32_at(record, 8), masked_crc32c(record.substr(0, 8)));
  EXPECT_EQ(record.substr(12, 3), "abc");
  EXPECT_EQ(u32_at(record, 15), masked_crc32c("abc"));
}

TEST(TfRecord, ReadingStopsAtATornOrDamagedRecord) {
  const auto file = fs::path(fresh_dir("torn")) / "events.out.tfevents.1";
  const std::string good = tensorboard::tfrecord("first") + tensorboard::tfrecord("second");
  std::ofstream(file, std::ios::binary) << good;
  auto scan = tensorboard::read_tfrecords(file.string());
  EXPECT_TRUE(scan.clean);
  EXPECT_EQ(scan.records, (std::vector<std::string>{"first", "second"}));

  append_bytes(file, tensorboard::tfrecord("third").substr(0, 14));  // a write cut short
  scan = tensorboard::read_tfrecords(file.string());
  EXPECT_FALSE(scan.clean);
  EXPECT_EQ(scan.records.size(), 2u);

  std::string flipped = good;
  flipped[14] ^= 1;  // a bit of "first"
  std::ofstream(file, std::ios::binary) << flipped;
  scan = tensorboard::read_tfrecords(file.string());
  EXPECT_FALSE(scan.clean);
  EXPECT_TRUE(scan.records.empty());
}

TEST(Event, AScalarIsWallTimeStepAndASummaryOfOneTaggedSimpleValue) {
  // Event{wall_time=1.5 (field 1, fixed64), step=7 (2, varint), summary (5) {value (1) {tag="a" (1),
  // simple_value=2.0f (2, fixed32)}}}, field numbers of TensorBoard's event.proto and summary.proto.
  const std::string expected("\x09\0\0\0\0\0\0\xF8\x3F"
                             "\x10\x07"
                             "\x2A\x0A"
                             "\x0A\x08"
                             "\x0A\x01"
                             "a"
                             "\x15\0\0\0\x40",
                             23);
  EXPECT_EQ(tensorboard::scalar_event(1.5, 7, "a", 2.0f), expected);
  EXPECT_EQ(tensorboard::event_step(expected), 7);
}

TEST(Event, TheFileVersionEventIsBrainEvent2AtStep0) {
  const auto event = tensorboard::file_version_event(1.5);
  EXPECT_EQ(event, std::string("\x09\0\0\0\0\0\0\xF8\x3F\x1A\x0D", 11) + "brain.Event:2");
  EXPECT_EQ(tensorboard::event_step(event), 0);
}

TEST(Event, AStepPastOneVarintByteReadsBack) {
  EXPECT_EQ(tensorboard::event_step(tensorboard::scalar_event(0, 1'234'567'890'123, "x", 1.0f)), 1'234'567'890'123);
}

envs::Image solid(int height, int width, uint8_t red) {
  envs::Image image;
  image.height = height;
  image.width = width;
  image.pixels.assign(static_cast<size_t>(height) * width * 3, 0);
  for (size_t i = 0; i < image.pixels.size(); i += 3) image.pixels[i] = red;
  return image;
}

TEST(FrameGrid, PutsFramesInRowsOfColumnsAndPadsTheLastRowBlack) {
  const auto grid = tensorboard::frame_grid({solid(2, 3, 10), solid(2, 3, 20), solid(2, 3, 30)}, 2);
  ASSERT_EQ(grid.height, 4);
  ASSERT_EQ(grid.width, 6);
  auto red_at = [&](int y, int x) { return grid.pixels[(static_cast<size_t>(y) * grid.width + x) * 3]; };
  EXPECT_EQ(red_at(0, 0), 10);
  EXPECT_EQ(red_at(1, 5), 20);
  EXPECT_EQ(red_at(2, 2), 30);
  EXPECT_EQ(red_at(3, 4), 0);
  EXPECT_NE(test_util::error_of([] { tensorboard::frame_grid({solid(2, 3, 0), solid(3, 3, 0)}, 2); }), "(no error)");
}

TEST(FrameGrid, EvenlySpacedFramesRunFromTheFirstToTheLast) {
  std::vector<envs::Image> frames;
  for (int i = 0; i < 10; ++i) frames.push_back(solid(1, 1, static_cast<uint8_t>(i)));
  const auto picked = tensorboard::evenly_spaced_frames(frames, 4);
  ASSERT_EQ(picked.size(), 4u);
  EXPECT_EQ(picked.front().pixels[0], 0);
  EXPECT_EQ(picked[1].pixels[0], 3);
  EXPECT_EQ(picked.back().pixels[0], 9);
  EXPECT_EQ(tensorboard::evenly_spaced_frames(frames, 20).size(), 10u);
}

TEST(EventFileWriter, StartsANewFileNamedByTimeAndHostThatReadsBackInOrder) {
  const auto dir = fresh_dir("writer");
  std::string first_path;
  {
    tensorboard::EventFileWriter writer(dir);
    writer.add_scalar(5, "loss", 0.25);
    writer.add_image(5, "frames", solid(4, 8, 200));
    writer.add_scalar(10, "loss", 0.125);
    writer.flush();
    first_path = writer.path();
  }
  char host[256] = {};
  gethostname(host, sizeof host - 1);
  const auto name = fs::path(first_path).filename().string();
  EXPECT_EQ(name.rfind("events.out.tfevents.", 0), 0u) << name;
  EXPECT_NE(name.find(std::string(".") + host), std::string::npos) << name;
  EXPECT_EQ(steps_of(first_path), (std::vector<int64_t>{0, 5, 5, 10}));
  const auto first_record = tensorboard::read_tfrecords(first_path).records.at(0);
  EXPECT_EQ(first_record.substr(first_record.size() - 13), "brain.Event:2");
  tensorboard::EventFileWriter second(dir);  // the same second: a name of its own, sorted after
  EXPECT_NE(second.path(), first_path);
  EXPECT_EQ(event_files(dir).size(), 2u);
  EXPECT_EQ(event_files(dir).front().string(), first_path);
}

TEST(EventFileWriter, AFailedWriteIsOneLineNamingTheFile) {
  const auto dir = fresh_dir("write_error");
  tensorboard::EventFileWriter writer(dir);
  writer.flush();
  rlimit saved{};
  getrlimit(RLIMIT_FSIZE, &saved);
  const auto previous = std::signal(SIGXFSZ, SIG_IGN);  // a file-size limit: EFBIG, as a full disk gives ENOSPC
  rlimit small = saved;
  small.rlim_cur = 4096;
  setrlimit(RLIMIT_FSIZE, &small);
  const auto error = test_util::error_of([&] {
    for (int i = 0; i < 1000; ++i) writer.add_scalar(i, "a_long_enough_tag_name", i);
    writer.flush();
  });
  setrlimit(RLIMIT_FSIZE, &saved);
  std::signal(SIGXFSZ, previous);
  EXPECT_NE(error.find("cannot write '" + writer.path() + "': File too large"), std::string::npos) << error;
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;

  const auto file = fs::path(fresh_dir("not_a_folder")) / "file";
  std::ofstream(file) << "x";
  EXPECT_NE(test_util::error_of([&] { tensorboard::EventFileWriter((file / "tb").string()); }).find((file / "tb").string()),
            std::string::npos);
}

TEST(EventFiles, DroppingEventsAfterAStepKeepsTheEarlierOnesAndCutsATornTail) {
  const auto dir = fresh_dir("drop");
  std::string path;
  {
    tensorboard::EventFileWriter writer(dir);
    for (int64_t step : {100, 200, 300}) writer.add_scalar(step, "x", static_cast<double>(step));
    writer.flush();
    path = writer.path();
  }
  append_bytes(path, tensorboard::tfrecord(tensorboard::scalar_event(0, 400, "x", 4)).substr(0, 20));
  tensorboard::drop_events_after(dir, 200);
  EXPECT_EQ(steps_of(path), (std::vector<int64_t>{0, 100, 200}));
  EXPECT_TRUE(tensorboard::read_tfrecords(path).clean);
  const auto unchanged = fs::last_write_time(path);
  tensorboard::drop_events_after(dir, 200);  // nothing to drop: the file is left as it is
  EXPECT_EQ(fs::last_write_time(path), unchanged);
  tensorboard::drop_events_after(dir + "/missing", 0);
}

// The 1-D reach toy (configs/reach1d/rlpd.yaml), 400 env steps: rows every 100, evaluations at 200
// and 400.
RunConfig short_reach_run(const std::string& name) {
  auto config = reach_toy_config(name, "qwm_tensorboard_runs");
  config.train.env_steps = 400;
  config.train.start_steps = 100;
  config.train.eval_every = 200;
  config.train.eval_episodes = 3;
  config.train.eval_parallel = 3;
  return config;
}

TEST(TensorBoardRun, TheEventFilesHoldEveryMetricsRowAndReadBackInPython) {
  const auto config = short_reach_run("whole");
  const auto run_dir = train(config).run_dir;
  const auto files = event_files(tensorboard_dir(run_dir));
  ASSERT_EQ(files.size(), 1u);
  size_t rows = read_metrics(run_dir).size();
  EXPECT_GT(rows, 40u);
  EXPECT_EQ(tensorboard::read_tfrecords(files[0].string()).records.size(), rows + 1);  // + the file version
  const auto output = check_in_python(run_dir, "--files 1");
  EXPECT_NE(output.find("tensorboard ok: 1 files, " + std::to_string(rows) + " scalars, 0 images"), std::string::npos)
      << output;
}

TEST(TensorBoardRun, AResumedRunAppendsAFileAndNoStepTwiceEvenAfterACrashPastItsCheckpoint) {
  auto config = short_reach_run("resumed");
  config.train.env_steps = 200;
  const auto run_dir = train(config).run_dir;  // checkpoint at 200
  // What a run killed after its checkpoint leaves: rows and events past it, a torn last record.
  std::ofstream(fs::path(run_dir) / "metrics.csv", std::ios::app) << "300,episodes,99\n";
  const auto first = event_files(tensorboard_dir(run_dir)).at(0);
  append_bytes(first, tensorboard::tfrecord(tensorboard::scalar_event(0, 300, "episodes", 99)));
  append_bytes(first, tensorboard::tfrecord(tensorboard::scalar_event(0, 300, "updates", 1)).substr(0, 30));

  TrainOptions resume;
  resume.resume = true;
  train(load_run_config_for_resume(run_dir, {"train.env_steps=400"}), resume);
  const auto files = event_files(tensorboard_dir(run_dir));
  ASSERT_EQ(files.size(), 2u);
  for (int64_t step : steps_of(files[0])) EXPECT_LE(step, 200);
  for (int64_t step : steps_of(files[1])) EXPECT_TRUE(step == 0 || step > 200) << step;
  const auto output = check_in_python(run_dir, "--files 2");
  EXPECT_NE(output.find("tensorboard ok: 2 files"), std::string::npos) << output;
}

TEST(TensorBoardRun, ARunThatFailsToStartLeavesNoEventFile) {
  auto config = short_reach_run("unstarted");
  config.replay.offline_data = "/nonexistent/demos.hdf5";
  EXPECT_NE(test_util::error_of([&] { train(config); }), "(no error)");
  EXPECT_FALSE(fs::exists(fs::path(config.runs_dir) / "unstarted" / "tb"));
}

TEST(TensorBoardRun, EvalVideoIsAFrameGridPerEvaluationOfAPixelRun) {
  RunConfig config;
  config.task = "libero_28";
  config.agent = "rlpd";
  config.runs_dir = ::testing::TempDir() + "qwm_tensorboard_runs";
  config.name = "pixel_video";
  fs::remove_all(fs::path(config.runs_dir) / config.name);
  config.critic.ensemble_size = 2;
  config.critic.hidden_sizes = {16};
  config.actor.hidden_sizes = {16};
  config.pixel.image_size = 32;
  config.pixel.conv_channels = 4;
  config.pixel.feature_dim = 8;
  config.pixel.shift_pad = 2;
  config.train.horizon = 12;
  config.train.env_steps = 12;
  config.train.start_steps = 6;
  config.train.batch = 4;
  config.train.utd = 1;
  config.train.log_every = 6;
  config.train.eval_every = 6;
  config.train.eval_episodes = 1;
  config.train.eval_parallel = 1;
  config.train.checkpoint_every = 0;
  config.train.progress = false;
  config.train.eval_video = true;
  config.replay.capacity = 100;
  const auto run_dir = train_pixel(config).run_dir;
  const auto output = check_in_python(run_dir, "--files 1 --images 2");
  EXPECT_NE(output.find("tensorboard ok: 1 files"), std::string::npos) << output;
}

TEST(TensorBoardRun, EvalVideoOnAStateTaskIsAConfigErrorForNow) {
  const auto error = test_util::error_of([] {
    load_run_config({std::string(QWM_SOURCE_DIR) + "/configs/reach1d/rlpd.yaml"}, {"train.eval_video=true"});
  });
  EXPECT_NE(error.find("train.eval_video"), std::string::npos) << error;
}

}  // namespace
}  // namespace qwm
