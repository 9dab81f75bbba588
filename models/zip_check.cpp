#include "models/zip_check.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <torch/csrc/jit/serialization/import.h>
#include <torch/serialize/input-archive.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <vector>

#include "models/pickle_check.h"

// The zip layout below is PKWARE's APPNOTE (6.3), sections 4.3.7 to 4.3.16; docs/reliability.md,
// "Checked archives", says what is checked and why.

namespace qwm::models {

ZipCheckError::ZipCheckError(const std::string& label, const std::string& detail, bool not_a_zip)
    : std::runtime_error("'" + label + (not_a_zip ? "' is not a zip archive: " : "' is corrupt: ") + detail),
      detail_(detail),
      not_a_zip_(not_a_zip) {}

namespace {

constexpr uint32_t kLocalHeaderSignature = 0x04034b50;
constexpr uint32_t kCentralHeaderSignature = 0x02014b50;
constexpr uint32_t kEndSignature = 0x06054b50;
constexpr uint32_t kZip64EndSignature = 0x06064b50;
constexpr uint32_t kZip64LocatorSignature = 0x07064b50;
constexpr uint32_t kDescriptorSignature = 0x08074b50;
constexpr uint64_t kLocalHeaderBytes = 30, kCentralHeaderBytes = 46, kEndBytes = 22;
constexpr uint64_t kZip64LocatorBytes = 20, kZip64EndBytes = 56;
constexpr uint64_t kMaxCommentBytes = 0xFFFF;
constexpr uint16_t kEncryptedFlag = 0x1, kDescriptorFlag = 0x8;
constexpr uint16_t kStored = 0, kDeflated = 8, kZip64ExtraId = 0x0001;
constexpr uint64_t kDeflateMaxRatio = 1032;  // deflate's largest inflation per input byte
constexpr size_t kChunkBytes = size_t{1} << 20;

// What is wrong, before the archive's label is added (check_zip_* turn it into ZipCheckError).
struct Damage : std::runtime_error {
  using std::runtime_error::runtime_error;
};
struct NotAZip : Damage {
  using Damage::Damage;
};
[[noreturn]] void damaged(const std::string& detail) { throw Damage(detail); }

uint16_t le16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | p[1] << 8); }
uint32_t le32(const uint8_t* p) { return le16(p) | static_cast<uint32_t>(le16(p + 2)) << 16; }
uint64_t le64(const uint8_t* p) { return le32(p) | static_cast<uint64_t>(le32(p + 4)) << 32; }

// ---- where the bytes come from -------------------------------------------------------------

class ByteSource {
 public:
  virtual ~ByteSource() = default;
  virtual uint64_t size() const = 0;
  // Exactly `n` bytes at `offset`; the caller keeps offset + n within size().
  virtual void read(uint64_t offset, void* out, size_t n) const = 0;

  std::vector<uint8_t> read_vector(uint64_t offset, size_t n) const {
    std::vector<uint8_t> bytes(n);
    read(offset, bytes.data(), n);
    return bytes;
  }
};

class FileSource final : public ByteSource {
 public:
  explicit FileSource(const std::string& path) : path_(path), fd_(::open(path.c_str(), O_RDONLY | O_CLOEXEC)) {
    if (fd_ < 0) throw std::runtime_error(fmt::format("cannot open '{}' for reading: {}", path, std::strerror(errno)));
    struct stat info {};
    if (::fstat(fd_, &info) != 0 || !S_ISREG(info.st_mode)) {
      ::close(fd_);
      throw std::runtime_error(fmt::format("'{}' is not a regular file", path));
    }
    size_ = static_cast<uint64_t>(info.st_size);
  }
  FileSource(const FileSource&) = delete;
  FileSource& operator=(const FileSource&) = delete;
  ~FileSource() override { ::close(fd_); }

  uint64_t size() const override { return size_; }
  void read(uint64_t offset, void* out, size_t n) const override {
    auto* at = static_cast<char*>(out);
    while (n > 0) {
      const ssize_t got = ::pread(fd_, at, n, static_cast<off_t>(offset));
      if (got < 0 && errno == EINTR) continue;
      if (got <= 0)
        throw std::runtime_error(fmt::format("cannot read '{}' at byte {}: {}", path_, offset,
                                             got < 0 ? std::strerror(errno) : "the file got shorter"));
      at += got;
      offset += static_cast<uint64_t>(got);
      n -= static_cast<size_t>(got);
    }
  }

 private:
  std::string path_;
  int fd_;
  uint64_t size_ = 0;
};

class MemorySource final : public ByteSource {
 public:
  MemorySource(const void* data, size_t size) : data_(static_cast<const uint8_t*>(data)), size_(size) {}
  uint64_t size() const override { return size_; }
  void read(uint64_t offset, void* out, size_t n) const override {
    if (n > 0) std::memcpy(out, data_ + offset, n);  // an empty read may come with no buffer (nullptr)
  }

 private:
  const uint8_t* data_;
  size_t size_;
};

// ---- the end records ----------------------------------------------------------------------

struct Directory {
  uint64_t entries = 0, offset = 0, bytes = 0;
  uint64_t limit = 0;  // where the first end record starts: the directory must end by here
};

// A LibTorch archive starts with its first entry's local header; another kind of file does not.
void check_starts_as_zip(const ByteSource& source) {
  const uint64_t size = source.size();
  if (size == 0) damaged("the file is empty");
  if (size < kEndBytes) damaged(fmt::format("{} bytes are too few for a zip archive (it needs 22 at least)", size));
  const auto start = source.read_vector(0, 4);
  if (le32(start.data()) != kLocalHeaderSignature) {
    std::string shown;
    for (const uint8_t c : start) shown += (c >= 0x20 && c < 0x7f) ? static_cast<char>(c) : '.';
    throw NotAZip(fmt::format("it starts with '{}', not with a zip local header", shown));
  }
}

// The end-of-central-directory record: the last one whose comment reaches the end of the file.
uint64_t find_end_record(const ByteSource& source) {
  const uint64_t size = source.size();
  const uint64_t tail = std::min(size, kEndBytes + kMaxCommentBytes);
  const std::vector<uint8_t> bytes = source.read_vector(size - tail, tail);
  for (uint64_t at = tail - kEndBytes + 1; at-- > 0;) {
    if (le32(&bytes[at]) == kEndSignature && at + kEndBytes + le16(&bytes[at + 20]) == tail) return size - tail + at;
  }
  damaged("no end-of-central-directory record at its end (a truncated file, or not a zip archive)");
}

bool has_zip64_locator(const ByteSource& source, uint64_t end_offset) {
  if (end_offset < kZip64LocatorBytes) return false;
  return le32(source.read_vector(end_offset - kZip64LocatorBytes, 4).data()) == kZip64LocatorSignature;
}

Directory read_zip64_end(const ByteSource& source, uint64_t end_offset) {
  const uint64_t locator_offset = end_offset - kZip64LocatorBytes;
  const auto locator = source.read_vector(locator_offset, kZip64LocatorBytes);
  const uint64_t offset = le64(&locator[8]);
  if (le32(&locator[4]) != 0 || le32(&locator[16]) > 1) damaged("its zip64 locator names other disks");
  if (offset > locator_offset || locator_offset - offset < kZip64EndBytes)
    damaged(fmt::format("its zip64 end record's offset {} is not inside the file before its locator", offset));
  const auto end = source.read_vector(offset, kZip64EndBytes);
  if (le32(&end[0]) != kZip64EndSignature) damaged(fmt::format("no zip64 end record at offset {}", offset));
  if (le32(&end[16]) != 0 || le32(&end[20]) != 0) damaged("its zip64 end record names other disks");
  Directory directory;
  directory.entries = le64(&end[32]);
  directory.bytes = le64(&end[40]);
  directory.offset = le64(&end[48]);
  directory.limit = offset;
  if (le64(&end[24]) != directory.entries) damaged("its zip64 end record counts two numbers of entries");
  return directory;
}

// A 32-bit field of the end record is either zip64's sentinel or the zip64 record's own value.
void expect_agrees(uint64_t field, uint64_t sentinel, uint64_t zip64_value, const char* what) {
  if (field != sentinel && field != zip64_value)
    damaged(fmt::format("its end record and its zip64 end record disagree on the {} ({} and {})", what, field,
                        zip64_value));
}

Directory read_directory_location(const ByteSource& source) {
  const uint64_t end_offset = find_end_record(source);
  const auto end = source.read_vector(end_offset, kEndBytes);
  if (le16(&end[4]) != 0 || le16(&end[6]) != 0 || le16(&end[8]) != le16(&end[10]))
    damaged("its end record describes an archive over several disks");
  const uint64_t entries = le16(&end[10]), bytes = le32(&end[12]), offset = le32(&end[16]);
  if (has_zip64_locator(source, end_offset)) {
    const Directory directory = read_zip64_end(source, end_offset);
    expect_agrees(entries, 0xFFFF, directory.entries, "number of entries");
    expect_agrees(bytes, 0xFFFFFFFF, directory.bytes, "central directory's size");
    expect_agrees(offset, 0xFFFFFFFF, directory.offset, "central directory's offset");
    return directory;
  }
  if (entries == 0xFFFF || bytes == 0xFFFFFFFF || offset == 0xFFFFFFFF)
    damaged("its end record defers to a zip64 end record that is not there");
  return {entries, offset, bytes, end_offset};
}

void check_directory_bounds(const Directory& d) {
  if (d.offset > d.limit || d.bytes > d.limit - d.offset)
    damaged(fmt::format("its central directory (offset {}, {} bytes) is not inside the file's first {} bytes",
                        d.offset, d.bytes, d.limit));
  if (d.bytes > kMaxCentralDirectoryBytes)
    damaged(fmt::format("its central directory of {} bytes is larger than the {} allowed", d.bytes,
                        kMaxCentralDirectoryBytes));
  if (d.entries == 0) damaged("the archive holds no entries");
  if (d.entries > d.bytes / kCentralHeaderBytes)
    damaged(fmt::format("its end record counts {} entries, more than its {}-byte central directory holds",
                        d.entries, d.bytes));
}

// ---- the central directory ----------------------------------------------------------------

struct Entry {
  uint64_t index = 0, count = 0;  // 1-based position in the central directory, and of how many
  std::string name;
  uint16_t flags = 0, method = 0;
  uint32_t crc = 0;
  uint64_t compressed = 0, uncompressed = 0, header_offset = 0;
  uint64_t data_offset = 0, record_end = 0;  // from the local header: the data, and past its descriptor
};

std::string printable(const std::string& name) {
  constexpr size_t kShown = 120;
  std::string out;
  for (const char c : name.substr(0, kShown)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  return name.size() > kShown ? out + "..." : out;
}

std::string label_of(const Entry& e) {
  if (e.name.empty()) return fmt::format("zip entry {} of {} (no name)", e.index, e.count);
  return fmt::format("zip entry '{}' ({} of {})", printable(e.name), e.index, e.count);
}

// The zip64 extra field holds, in this order, each value whose 32-bit field is the sentinel.
void apply_zip64_extra(Entry& e, const uint8_t* extra, size_t size, bool offset_deferred) {
  const bool sizes_deferred[2] = {e.uncompressed == 0xFFFFFFFF, e.compressed == 0xFFFFFFFF};
  for (size_t at = 0; at < size;) {
    if (size - at < 4) damaged(label_of(e) + ": its extra field is malformed");
    const uint16_t id = le16(extra + at), length = le16(extra + at + 2);
    if (size - at - 4 < length) damaged(label_of(e) + ": its extra field is malformed");
    if (id == kZip64ExtraId) {
      const uint8_t* value = extra + at + 4;
      const uint8_t* const end = value + length;
      auto take = [&](uint64_t& field) {
        if (end - value < 8) damaged(label_of(e) + ": its zip64 extra field is too short");
        field = le64(value);
        value += 8;
      };
      if (sizes_deferred[0]) take(e.uncompressed);
      if (sizes_deferred[1]) take(e.compressed);
      if (offset_deferred) take(e.header_offset);
      return;
    }
    at += 4 + length;
  }
  if (sizes_deferred[0] || sizes_deferred[1] || offset_deferred)
    damaged(label_of(e) + ": it defers its sizes to a zip64 extra field that is not there");
}

void check_entry_fields(const Entry& e) {
  if (e.name.empty()) damaged(label_of(e) + ": its name is empty");
  if (e.flags & kEncryptedFlag) damaged(label_of(e) + ": it is encrypted, which LibTorch cannot read");
  if (e.method != kStored && e.method != kDeflated)
    damaged(fmt::format("{}: it uses compression method {}; LibTorch reads stored (0) and deflated (8) entries only",
                        label_of(e), e.method));
  if (e.method == kStored && e.compressed != e.uncompressed)
    damaged(fmt::format("{}: it is stored, yet its sizes differ ({} bytes in the file, {} listed)", label_of(e),
                        e.compressed, e.uncompressed));
  if (e.method == kDeflated && e.uncompressed > kMaxDeflatedEntryBytes)
    damaged(fmt::format("{}: it claims to inflate to {} bytes, more than the {} a deflated entry may hold",
                        label_of(e), e.uncompressed, kMaxDeflatedEntryBytes));
  if (e.method == kDeflated && e.uncompressed > e.compressed * kDeflateMaxRatio + 64)
    damaged(fmt::format("{}: it claims to inflate to {} bytes, more than deflate makes of {} bytes", label_of(e),
                        e.uncompressed, e.compressed));
}

// One central directory record at `at`; returns where the next one starts.
size_t parse_central_entry(const std::vector<uint8_t>& directory, size_t at, Entry& e) {
  const std::string where = fmt::format("zip central directory record {} of {}", e.index, e.count);
  if (directory.size() - at < kCentralHeaderBytes) damaged(where + ": the central directory ends inside it");
  const uint8_t* h = &directory[at];
  if (le32(h) != kCentralHeaderSignature) damaged(where + ": no central directory signature");
  const size_t name_bytes = le16(h + 28), extra_bytes = le16(h + 30), comment_bytes = le16(h + 32);
  if (directory.size() - at - kCentralHeaderBytes < name_bytes + extra_bytes + comment_bytes)
    damaged(where + ": its name and extra fields run past the central directory");
  e.flags = le16(h + 8);
  e.method = le16(h + 10);
  e.crc = le32(h + 16);
  e.compressed = le32(h + 20);
  e.uncompressed = le32(h + 24);
  e.header_offset = le32(h + 42);
  e.name.assign(reinterpret_cast<const char*>(h + kCentralHeaderBytes), name_bytes);
  if (le16(h + 34) != 0 && le16(h + 34) != 0xFFFF) damaged(label_of(e) + ": it starts on another disk");
  apply_zip64_extra(e, h + kCentralHeaderBytes + name_bytes, extra_bytes, e.header_offset == 0xFFFFFFFF);
  check_entry_fields(e);
  return at + kCentralHeaderBytes + name_bytes + extra_bytes + comment_bytes;
}

std::vector<Entry> read_central_directory(const ByteSource& source, const Directory& d) {
  const std::vector<uint8_t> directory = source.read_vector(d.offset, d.bytes);
  std::vector<Entry> entries;
  entries.reserve(d.entries);
  size_t at = 0;
  for (uint64_t i = 0; i < d.entries; ++i) {
    entries.emplace_back();
    entries.back().index = i + 1;
    entries.back().count = d.entries;
    at = parse_central_entry(directory, at, entries.back());
  }
  if (at != directory.size())
    damaged(fmt::format("its central directory has {} bytes after its {} records", directory.size() - at, d.entries));
  return entries;
}

// ---- local headers ------------------------------------------------------------------------

// The data descriptor after the data (bit 3, as LibTorch writes it): [signature] CRC-32, sizes.
void check_descriptor(const ByteSource& source, Entry& e, uint64_t data_end, uint64_t limit) {
  const uint64_t room = std::min<uint64_t>(limit - data_end, 16);
  if (room < 12) damaged(label_of(e) + ": its data descriptor runs into the central directory");
  const auto bytes = source.read_vector(data_end, room);
  const bool signed_descriptor = le32(&bytes[0]) == kDescriptorSignature && room == 16;
  const uint32_t crc = le32(&bytes[signed_descriptor ? 4 : 0]);
  if (crc != e.crc)
    damaged(fmt::format("{}: its data descriptor's CRC-32 {:08x} differs from the directory's {:08x}", label_of(e), crc,
                        e.crc));
  e.record_end = data_end + (signed_descriptor ? 16 : 12);
}

void check_local_values(const Entry& e, const uint8_t* h) {
  const uint32_t crc = le32(h + 14), compressed = le32(h + 18), uncompressed = le32(h + 22);
  const bool sizes_agree = (compressed == 0xFFFFFFFF || compressed == e.compressed) &&
                           (uncompressed == 0xFFFFFFFF || uncompressed == e.uncompressed);
  if (crc != e.crc || !sizes_agree)
    damaged(label_of(e) + ": its local header's CRC-32 or sizes differ from the central directory's");
}

void check_local_name(const ByteSource& source, const Entry& e, uint64_t name_bytes) {
  const auto bytes = source.read_vector(e.header_offset + kLocalHeaderBytes, name_bytes);
  const std::string name(bytes.begin(), bytes.end());
  if (name != e.name) damaged(fmt::format("{}: its local header names it '{}'", label_of(e), printable(name)));
}

void check_local_header(const ByteSource& source, Entry& e, uint64_t limit) {
  if (e.header_offset > limit || limit - e.header_offset < kLocalHeaderBytes)
    damaged(fmt::format("{}: its local header offset {} is not inside the data before the central directory "
                        "(offset {})", label_of(e), e.header_offset, limit));
  const auto h = source.read_vector(e.header_offset, kLocalHeaderBytes);
  if (le32(&h[0]) != kLocalHeaderSignature)
    damaged(fmt::format("{}: no local header at offset {}", label_of(e), e.header_offset));
  const uint64_t name_bytes = le16(&h[26]), extra_bytes = le16(&h[28]);
  e.data_offset = e.header_offset + kLocalHeaderBytes + name_bytes + extra_bytes;
  if (e.data_offset > limit) damaged(label_of(e) + ": its local header runs into the central directory");
  check_local_name(source, e, name_bytes);
  const uint16_t flags = le16(&h[6]), method = le16(&h[8]);
  if (method != e.method)
    damaged(fmt::format("{}: its local header says method {}, the directory {}", label_of(e), method, e.method));
  if (e.compressed > limit - e.data_offset)
    damaged(fmt::format("{}: its {} bytes from offset {} run past the central directory at offset {} (the archive "
                        "has {} bytes)", label_of(e), e.compressed, e.data_offset, limit, source.size()));
  const uint64_t data_end = e.data_offset + e.compressed;
  e.record_end = data_end;
  if (flags & kDescriptorFlag)
    check_descriptor(source, e, data_end, limit);
  else
    check_local_values(e, h.data());
}

// No two entries share bytes: each record ends before the next one (in file order) begins.
void check_no_overlap(const std::vector<Entry>& entries) {
  std::vector<const Entry*> by_offset;
  for (const auto& e : entries) by_offset.push_back(&e);
  std::sort(by_offset.begin(), by_offset.end(),
            [](const Entry* a, const Entry* b) { return a->header_offset < b->header_offset; });
  for (size_t i = 1; i < by_offset.size(); ++i) {
    if (by_offset[i - 1]->record_end > by_offset[i]->header_offset)
      damaged(fmt::format("{}: it overlaps {}", label_of(*by_offset[i]), label_of(*by_offset[i - 1])));
  }
}

// ---- CRC-32 of each entry's bytes ----------------------------------------------------------

struct Buffers {
  std::vector<uint8_t> in = std::vector<uint8_t>(kChunkBytes), out = std::vector<uint8_t>(kChunkBytes);
  std::vector<uint8_t>* keep = nullptr;  // when set, the entry's bytes are appended here too
};

uint32_t stored_crc(const ByteSource& source, const Entry& e, Buffers& buffers) {
  uLong crc = crc32(0L, Z_NULL, 0);
  for (uint64_t done = 0; done < e.compressed;) {
    const size_t n = static_cast<size_t>(std::min<uint64_t>(kChunkBytes, e.compressed - done));
    source.read(e.data_offset + done, buffers.in.data(), n);
    crc = crc32(crc, buffers.in.data(), static_cast<uInt>(n));
    if (buffers.keep) buffers.keep->insert(buffers.keep->end(), buffers.in.begin(), buffers.in.begin() + n);
    done += n;
  }
  return static_cast<uint32_t>(crc);
}

class Inflater {
 public:
  Inflater() {
    if (inflateInit2(&stream_, -MAX_WBITS) != Z_OK) throw std::bad_alloc();
  }
  Inflater(const Inflater&) = delete;
  Inflater& operator=(const Inflater&) = delete;
  ~Inflater() { inflateEnd(&stream_); }
  z_stream& stream() { return stream_; }

 private:
  z_stream stream_{};
};

// Inflates in chunks, never holding more than one chunk of output, and stops at the listed size.
uint32_t inflated_crc(const ByteSource& source, const Entry& e, Buffers& buffers) {
  Inflater inflater;
  z_stream& z = inflater.stream();
  uLong crc = crc32(0L, Z_NULL, 0);
  uint64_t read = 0, produced = 0;
  for (int status = Z_OK; status != Z_STREAM_END;) {
    if (z.avail_in == 0 && read < e.compressed) {
      const size_t n = static_cast<size_t>(std::min<uint64_t>(kChunkBytes, e.compressed - read));
      source.read(e.data_offset + read, buffers.in.data(), n);
      read += n;
      z.next_in = buffers.in.data();
      z.avail_in = static_cast<uInt>(n);
    }
    z.next_out = buffers.out.data();
    z.avail_out = static_cast<uInt>(kChunkBytes);
    status = inflate(&z, Z_NO_FLUSH);
    if (status == Z_BUF_ERROR) damaged(label_of(e) + ": its deflated bytes end before the deflate stream does");
    if (status != Z_OK && status != Z_STREAM_END)
      damaged(fmt::format("{}: its deflated bytes are corrupt ({})", label_of(e), z.msg ? z.msg : "zlib"));
    const size_t got = kChunkBytes - z.avail_out;
    produced += got;
    if (produced > e.uncompressed)
      damaged(fmt::format("{}: it inflates to more than the {} bytes listed", label_of(e), e.uncompressed));
    crc = crc32(crc, buffers.out.data(), static_cast<uInt>(got));
    if (buffers.keep) buffers.keep->insert(buffers.keep->end(), buffers.out.begin(), buffers.out.begin() + got);
  }
  if (produced != e.uncompressed)
    damaged(fmt::format("{}: it inflates to {} bytes, {} are listed", label_of(e), produced, e.uncompressed));
  if (read != e.compressed || z.avail_in != 0)
    damaged(label_of(e) + ": its deflate stream ends before its bytes do");
  return static_cast<uint32_t>(crc);
}

void check_crc(const ByteSource& source, const Entry& e, Buffers& buffers) {
  const uint32_t crc = e.method == kStored ? stored_crc(source, e, buffers) : inflated_crc(source, e, buffers);
  if (crc != e.crc)
    damaged(fmt::format("{}: CRC-32 mismatch (the directory says {:08x}, its bytes give {:08x})", label_of(e), e.crc,
                        crc));
}

// ---- the pickles ------------------------------------------------------------------------------

bool is_pickle(const std::string& name) {
  auto ends_with = [&](const std::string& tail) {
    return name.size() >= tail.size() && name.compare(name.size() - tail.size(), tail.size(), tail) == 0;
  };
  return ends_with(".pkl") || ends_with("debug_pkl");
}

// The tensors of "<folder>/data.pkl" are the records "<folder>/data/<key>" (constants.pkl's under
// constants/), as LibTorch's reader looks them up.
void check_entry_pickle(const std::vector<uint8_t>& bytes, const Entry& e, const std::vector<Entry>& entries) {
  const std::string stem = e.name.substr(0, e.name.size() - 4) + "/";
  const StorageRecordBytes record_bytes = [&](const std::string& key) -> std::optional<uint64_t> {
    for (const auto& other : entries)
      if (other.name == stem + key) return other.uncompressed;
    return std::nullopt;
  };
  try {
    check_pickle(bytes.data(), bytes.size(), record_bytes);
  } catch (const PickleError& problem) {
    damaged(label_of(e) + ": " + problem.what());
  }
}

ZipSummary check_source(const ByteSource& source) {
  check_starts_as_zip(source);
  const Directory directory = read_directory_location(source);
  check_directory_bounds(directory);
  std::vector<Entry> entries = read_central_directory(source, directory);
  for (auto& e : entries) check_local_header(source, e, directory.offset);
  check_no_overlap(entries);
  Buffers buffers;
  ZipSummary summary;
  for (const auto& e : entries) {
    std::vector<uint8_t> pickle;
    const bool read_pickle = is_pickle(e.name);
    if (read_pickle && e.uncompressed > kMaxPickleBytes)
      damaged(fmt::format("{}: a pickle of {} bytes (at most {} are read)", label_of(e), e.uncompressed, kMaxPickleBytes));
    buffers.keep = read_pickle ? &pickle : nullptr;
    check_crc(source, e, buffers);
    if (read_pickle) check_entry_pickle(pickle, e, entries);
    summary.data_bytes += e.compressed;
    summary.deflated_entries += e.method == kDeflated ? 1 : 0;
    summary.pickles += read_pickle ? 1 : 0;
  }
  summary.entries = entries.size();
  return summary;
}

}  // namespace

ZipSummary check_zip_file(const std::string& path) {
  const FileSource source(path);
  try {
    return check_source(source);
  } catch (const NotAZip& problem) {
    throw ZipCheckError(path, problem.what(), /*not_a_zip=*/true);
  } catch (const Damage& damage) {
    throw ZipCheckError(path, damage.what());
  }
}

ZipSummary check_zip_bytes(const void* data, size_t size, const std::string& label) {
  const MemorySource source(data, size);
  try {
    return check_source(source);
  } catch (const NotAZip& problem) {
    throw ZipCheckError(label, problem.what(), /*not_a_zip=*/true);
  } catch (const Damage& damage) {
    throw ZipCheckError(label, damage.what());
  }
}

void load_checked_archive(torch::serialize::InputArchive& archive, const std::string& path) {
  check_zip_file(path);
  archive.load_from(path);
}

torch::jit::Module load_checked_torchscript(const std::string& path) {
  check_zip_file(path);
  return torch::jit::load(path);
}

}  // namespace qwm::models
