#include "qwm/tensorboard.h"

#include <fmt/format.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <ctime>
#include <fstream>
#include <iterator>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <system_error>

#include "models/atomic_file.h"

namespace fs = std::filesystem;

namespace qwm::tensorboard {
namespace {

// ---- CRC-32C, one table lookup a byte.

constexpr uint32_t kCastagnoliReflected = 0x82F63B78u;

constexpr std::array<uint32_t, 256> make_crc32c_table() {
  std::array<uint32_t, 256> table{};
  for (uint32_t byte = 0; byte < 256; ++byte) {
    uint32_t crc = byte;
    for (int bit = 0; bit < 8; ++bit) crc = (crc >> 1) ^ ((crc & 1u) ? kCastagnoliReflected : 0u);
    table[byte] = crc;
  }
  return table;
}

constexpr auto kCrc32cTable = make_crc32c_table();

// ---- Little-endian integers and protobuf's wire encoding (varints, tags, length-delimited fields).

void put_little_endian(std::string& out, uint64_t value, int bytes) {
  for (int i = 0; i < bytes; ++i) out.push_back(static_cast<char>((value >> (8 * i)) & 0xFF));
}

uint64_t get_little_endian(std::string_view bytes, int count) {
  uint64_t value = 0;
  for (int i = 0; i < count; ++i) value |= static_cast<uint64_t>(static_cast<uint8_t>(bytes[i])) << (8 * i);
  return value;
}

enum WireType : uint32_t { kVarint = 0, kFixed64 = 1, kLengthDelimited = 2, kFixed32 = 5 };

void put_varint(std::string& out, uint64_t value) {
  while (value >= 0x80) {
    out.push_back(static_cast<char>((value & 0x7F) | 0x80));
    value >>= 7;
  }
  out.push_back(static_cast<char>(value));
}

void put_tag(std::string& out, uint32_t field, WireType type) { put_varint(out, (field << 3) | type); }

void put_varint_field(std::string& out, uint32_t field, uint64_t value) {
  put_tag(out, field, kVarint);
  put_varint(out, value);
}

void put_bytes_field(std::string& out, uint32_t field, std::string_view bytes) {
  put_tag(out, field, kLengthDelimited);
  put_varint(out, bytes.size());
  out.append(bytes);
}

void put_double_field(std::string& out, uint32_t field, double value) {
  uint64_t bits;
  std::memcpy(&bits, &value, sizeof bits);
  put_tag(out, field, kFixed64);
  put_little_endian(out, bits, 8);
}

void put_float_field(std::string& out, uint32_t field, float value) {
  uint32_t bits;
  std::memcpy(&bits, &value, sizeof bits);
  put_tag(out, field, kFixed32);
  put_little_endian(out, bits, 4);
}

// Reads a varint at `at`, advancing it; throws when the bytes end inside it.
uint64_t get_varint(std::string_view bytes, size_t& at) {
  uint64_t value = 0;
  for (int shift = 0; shift < 64 && at < bytes.size(); shift += 7) {
    const auto byte = static_cast<uint8_t>(bytes[at++]);
    value |= static_cast<uint64_t>(byte & 0x7F) << shift;
    if ((byte & 0x80) == 0) return value;
  }
  throw std::runtime_error("not a protobuf message: a varint runs past its end");
}

// Skips the value of a field of wire type `type` at `at`.
void skip_field_value(std::string_view bytes, size_t& at, uint64_t type) {
  if (type == kVarint) {
    get_varint(bytes, at);
    return;
  }
  uint64_t size = 0;
  if (type == kFixed64) size = 8;
  else if (type == kFixed32) size = 4;
  else if (type == kLengthDelimited) size = get_varint(bytes, at);
  else throw std::runtime_error(fmt::format("not a protobuf message: wire type {}", type));
  if (size > bytes.size() - at) throw std::runtime_error("not a protobuf message: a field runs past its end");
  at += size;
}

// ---- tensorflow.Event, Summary, Summary.Value, Summary.Image (field numbers of event.proto, summary.proto).

namespace event_field {
constexpr uint32_t kWallTime = 1, kStep = 2, kFileVersion = 3, kSummary = 5;
}
constexpr uint32_t kSummaryValue = 1;
namespace value_field {
constexpr uint32_t kTag = 1, kSimpleValue = 2, kImage = 4;
}
namespace image_field {
constexpr uint32_t kHeight = 1, kWidth = 2, kColorspace = 3, kEncoded = 4;
}
constexpr int kColorspaceRgb = 3;

std::string event_header(double wall_time, int64_t step) {
  std::string event;
  put_double_field(event, event_field::kWallTime, wall_time);
  if (step != 0) put_varint_field(event, event_field::kStep, static_cast<uint64_t>(step));  // proto3: 0 is omitted
  return event;
}

// An Event holding a Summary of one Value: its tag, then `value_fields` (the value's own oneof).
std::string summary_event(double wall_time, int64_t step, std::string_view tag, const std::string& value_fields) {
  std::string value;
  put_bytes_field(value, value_field::kTag, tag);
  value += value_fields;
  std::string summary;
  put_bytes_field(summary, kSummaryValue, value);
  std::string event = event_header(wall_time, step);
  put_bytes_field(event, event_field::kSummary, summary);
  return event;
}

std::string png_of(const envs::Image& rgb) {
  if (rgb.channels != 3 || rgb.pixels.size() != static_cast<size_t>(rgb.height) * rgb.width * 3)
    throw std::invalid_argument(fmt::format("an image summary takes RGB pixels, not {} x {} x {} ({} bytes)", rgb.height,
                                            rgb.width, rgb.channels, rgb.pixels.size()));
  const cv::Mat view(rgb.height, rgb.width, CV_8UC3, const_cast<uint8_t*>(rgb.pixels.data()));
  cv::Mat bgr;
  cv::cvtColor(view, bgr, cv::COLOR_RGB2BGR);  // imencode takes OpenCV's BGR order
  std::vector<uchar> png;
  if (!cv::imencode(".png", bgr, png)) throw std::runtime_error("OpenCV could not encode a PNG");
  return std::string(png.begin(), png.end());
}

double unix_seconds_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::string host_name() {
  char name[256] = {};
  if (gethostname(name, sizeof name - 1) != 0 || name[0] == '\0') return "localhost";
  return name;
}

// events.out.tfevents.<unix seconds>.<hostname>, with ".<n>" when a file of that name exists.
fs::path new_event_file_path(const fs::path& dir) {
  const std::string base = fmt::format("events.out.tfevents.{}.{}", static_cast<int64_t>(std::time(nullptr)), host_name());
  fs::path path = dir / base;
  for (int n = 1; fs::exists(path); ++n) path = dir / fmt::format("{}.{}", base, n);
  return path;
}

std::vector<fs::path> event_files_of(const fs::path& dir) {
  std::vector<fs::path> files;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return files;
  for (const auto& entry : fs::directory_iterator(dir))
    if (entry.is_regular_file() && is_event_file(entry.path())) files.push_back(entry.path());
  return files;
}

}  // namespace

uint32_t crc32c(std::string_view bytes) {
  uint32_t crc = 0xFFFFFFFFu;
  for (char c : bytes) crc = kCrc32cTable[(crc ^ static_cast<uint8_t>(c)) & 0xFF] ^ (crc >> 8);
  return crc ^ 0xFFFFFFFFu;
}

uint32_t masked_crc32c(std::string_view bytes) {
  const uint32_t crc = crc32c(bytes);
  return ((crc >> 15) | (crc << 17)) + 0xa282ead8u;
}

std::string tfrecord(std::string_view data) {
  std::string record;
  put_little_endian(record, data.size(), 8);
  put_little_endian(record, masked_crc32c(record), 4);
  record.append(data);
  put_little_endian(record, masked_crc32c(data), 4);
  return record;
}

RecordScan read_tfrecords(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(fmt::format("cannot read '{}'", path));
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string_view all(bytes);
  RecordScan scan;
  size_t at = 0;
  while (at < all.size()) {
    if (all.size() - at < 12 || get_little_endian(all.substr(at + 8), 4) != masked_crc32c(all.substr(at, 8))) break;
    const uint64_t length = get_little_endian(all.substr(at), 8);
    if (length > all.size() - at - 12 || all.size() - at - 12 - length < 4) break;
    const auto data = all.substr(at + 12, length);
    if (get_little_endian(all.substr(at + 12 + length), 4) != masked_crc32c(data)) break;
    scan.records.emplace_back(data);
    at += 12 + length + 4;
  }
  scan.clean = at == all.size();
  return scan;
}

std::string file_version_event(double wall_time) {
  std::string event = event_header(wall_time, 0);
  put_bytes_field(event, event_field::kFileVersion, "brain.Event:2");
  return event;
}

std::string scalar_event(double wall_time, int64_t step, std::string_view tag, float value) {
  std::string fields;
  put_float_field(fields, value_field::kSimpleValue, value);
  return summary_event(wall_time, step, tag, fields);
}

std::string image_event(double wall_time, int64_t step, std::string_view tag, const envs::Image& rgb) {
  std::string image;
  put_varint_field(image, image_field::kHeight, static_cast<uint64_t>(rgb.height));
  put_varint_field(image, image_field::kWidth, static_cast<uint64_t>(rgb.width));
  put_varint_field(image, image_field::kColorspace, kColorspaceRgb);
  put_bytes_field(image, image_field::kEncoded, png_of(rgb));
  std::string fields;
  put_bytes_field(fields, value_field::kImage, image);
  return summary_event(wall_time, step, tag, fields);
}

int64_t event_step(std::string_view event) {
  int64_t step = 0;
  size_t at = 0;
  while (at < event.size()) {
    const uint64_t tag = get_varint(event, at);
    if ((tag >> 3) == event_field::kStep && (tag & 7) == kVarint) step = static_cast<int64_t>(get_varint(event, at));
    else skip_field_value(event, at, tag & 7);
  }
  return step;
}

envs::Image frame_grid(const std::vector<envs::Image>& frames, int columns) {
  if (frames.empty() || columns < 1) throw std::invalid_argument("frame_grid: no frames, or fewer than 1 column");
  const auto& first = frames.front();
  const int cols = std::min<int>(columns, static_cast<int>(frames.size()));
  const int rows = (static_cast<int>(frames.size()) + cols - 1) / cols;
  envs::Image grid;
  grid.height = rows * first.height;
  grid.width = cols * first.width;
  grid.channels = first.channels;
  grid.pixels.assign(static_cast<size_t>(grid.height) * grid.width * grid.channels, 0);
  const size_t frame_row = static_cast<size_t>(first.width) * first.channels;
  for (size_t i = 0; i < frames.size(); ++i) {
    const auto& frame = frames[i];
    if (frame.height != first.height || frame.width != first.width || frame.channels != first.channels)
      throw std::invalid_argument("frame_grid: the frames differ in size");
    const size_t x0 = (i % cols) * frame_row, y0 = (i / cols) * static_cast<size_t>(first.height);
    for (int y = 0; y < frame.height; ++y)
      std::memcpy(grid.pixels.data() + (y0 + y) * grid.width * grid.channels + x0, frame.pixels.data() + y * frame_row,
                  frame_row);
  }
  return grid;
}

std::vector<envs::Image> evenly_spaced_frames(const std::vector<envs::Image>& frames, size_t count) {
  if (count == 0) return {};
  if (frames.size() <= count) return frames;
  if (count == 1) return {frames.front()};
  std::vector<envs::Image> picked;
  for (size_t i = 0; i < count; ++i)
    picked.push_back(frames[static_cast<size_t>(std::lround(static_cast<double>(i) * (frames.size() - 1) / (count - 1)))]);
  return picked;
}

bool is_event_file(const fs::path& path) {
  const auto name = path.filename().string();
  return name.find("tfevents") != std::string::npos && name.find(".tmp.") == std::string::npos;  // not a rewrite's temp file
}

void drop_events_after(const std::string& dir, int64_t step) {
  for (const auto& path : event_files_of(dir)) {
    const auto scan = read_tfrecords(path.string());
    std::string kept;
    bool dropped = !scan.clean;
    for (const auto& record : scan.records) {
      if (event_step(record) <= step) kept += tfrecord(record);
      else dropped = true;
    }
    if (dropped) write_file_atomically(path.string(), kept);
  }
}

void remove_event_files(const std::string& dir) {
  std::error_code ec;
  for (const auto& path : event_files_of(dir)) fs::remove(path, ec);
  fs::remove(dir, ec);  // only when empty
}

EventFileWriter::EventFileWriter(const std::string& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw std::runtime_error(fmt::format("cannot create '{}': {}", dir, ec.message()));
  path_ = new_event_file_path(dir).string();
  out_.open(path_, std::ios::binary);
  if (!out_) throw std::runtime_error(fmt::format("cannot create '{}': {}", path_, std::strerror(errno)));
  write_event(file_version_event(unix_seconds_now()));
}

void EventFileWriter::add_scalar(int64_t step, std::string_view tag, double value) {
  write_event(scalar_event(unix_seconds_now(), step, tag, static_cast<float>(value)));
}

void EventFileWriter::add_image(int64_t step, std::string_view tag, const envs::Image& rgb) {
  write_event(image_event(unix_seconds_now(), step, tag, rgb));
}

void EventFileWriter::write_event(const std::string& event) {
  const std::string record = tfrecord(event);
  out_.write(record.data(), static_cast<std::streamsize>(record.size()));
  if (!out_ && first_error_ == 0) first_error_ = errno != 0 ? errno : EIO;
}

void EventFileWriter::flush() {
  out_.flush();
  if (!out_ && first_error_ == 0) first_error_ = errno != 0 ? errno : EIO;
  if (first_error_ != 0)
    throw std::runtime_error(fmt::format("cannot write '{}': {}; the run stops here, resume it from its last "
                                         "checkpoint with --resume",
                                         path_, std::strerror(first_error_)));
}

}  // namespace qwm::tensorboard
