#pragma once
// TensorBoard event files, written by hand (no protoc, no TensorFlow; docs/training.md
// "TensorBoard"). An event file is a sequence of TFRecords: the data's length as a little-endian
// uint64, the masked CRC-32C of those 8 bytes, the data, the masked CRC-32C of the data. Each
// record's data is one tensorflow.Event in protobuf's wire encoding (TensorBoard's
// compat/proto/event.proto and summary.proto): the first event of a file names the format
// (file_version "brain.Event:2"), every other one holds one summary value, a scalar
// (simple_value, float32) or a PNG image.
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <vector>

#include "envs/env.h"  // envs::Image

namespace qwm::tensorboard {

// CRC-32C (Castagnoli: reflected polynomial 0x82F63B78, initial and final XOR 0xFFFFFFFF), as
// iSCSI and TFRecord use it: crc32c("123456789") = 0xE3069283.
uint32_t crc32c(std::string_view bytes);
// TFRecord's checksum of `bytes`: their CRC-32C rotated right by 15 bits, plus 0xa282ead8.
uint32_t masked_crc32c(std::string_view bytes);
// `data` framed as one TFRecord.
std::string tfrecord(std::string_view data);

// The records of a file, in order, up to the first one that is cut short or fails a CRC (a write
// interrupted by a kill or a full disk); `clean` is false when bytes follow the last good record.
struct RecordScan {
  std::vector<std::string> records;
  bool clean = true;
};
RecordScan read_tfrecords(const std::string& path);

// Serialized tensorflow.Event messages. wall_time: seconds since the Unix epoch.
std::string file_version_event(double wall_time);  // step 0, file_version "brain.Event:2"
std::string scalar_event(double wall_time, int64_t step, std::string_view tag, float value);
// An RGB image (channels 3), PNG-encoded, with its height, width and colorspace 3 (RGB).
std::string image_event(double wall_time, int64_t step, std::string_view tag, const envs::Image& rgb);
// The step field of a serialized Event (0 when absent, as protobuf's proto3 default); throws
// std::runtime_error for bytes that are no protobuf message.
int64_t event_step(std::string_view event);

// Frames of one size side by side, `columns` to a row, the last row padded with black.
envs::Image frame_grid(const std::vector<envs::Image>& frames, int columns);
// `count` frames spread evenly from the first to the last (all of them when there are fewer).
std::vector<envs::Image> evenly_spaced_frames(const std::vector<envs::Image>& frames, size_t count);

// Whether `path` is an event file (its name holds "tfevents", as TensorBoard looks for), and not the
// temp file of an interrupted rewrite (models/atomic_file.h).
bool is_event_file(const std::filesystem::path& path);
// Rewrites each event file of `dir` without its events after `step` and without a torn tail
// (atomically, models/atomic_file.h), so that the folder holds what a run had at a checkpoint.
// Files that need no change are left as they are; a missing `dir` is no error.
void drop_events_after(const std::string& dir, int64_t step);
// Removes the event files of `dir`, and `dir` itself when that empties it.
void remove_event_files(const std::string& dir);

// A new event file in `dir` (created if needed), events.out.tfevents.<unix seconds>.<hostname>
// (".<n>" appended when that name is taken), that starts with the file-version event. Events are
// buffered; flush() writes them and throws a one-line std::runtime_error naming the file when it
// could not (a full disk).
class EventFileWriter {
 public:
  explicit EventFileWriter(const std::string& dir);
  void add_scalar(int64_t step, std::string_view tag, double value);  // stored as float32
  void add_image(int64_t step, std::string_view tag, const envs::Image& rgb);
  void flush();
  const std::string& path() const { return path_; }

 private:
  void write_event(const std::string& event);
  std::string path_;
  std::ofstream out_;
  int first_error_ = 0;  // errno of the first failed write
};

}  // namespace qwm::tensorboard
