// models/zip_check.h: LibTorch archives are checked by our own code before LibTorch parses them
// (docs/reliability.md, "Checked archives"). A valid archive passes; each kind of damage is one
// line naming the file and, where there is one, the first bad entry.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/script.h>
#include <torch/torch.h>

#include <zlib.h>

#include <filesystem>
#include <fstream>
#include <iterator>

#include "models/checkpoint.h"
#include "models/zip_check.h"

namespace qwm::models {
namespace {

namespace fs = std::filesystem;

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

uint32_t le(const std::string& b, size_t at, int bytes) {
  uint32_t value = 0;
  for (int i = bytes - 1; i >= 0; --i) value = value << 8 | static_cast<unsigned char>(b[at + static_cast<size_t>(i)]);
  return value;
}

void put_le(std::string& b, size_t at, uint64_t value, int bytes) {
  for (int i = 0; i < bytes; ++i) b[at + static_cast<size_t>(i)] = static_cast<char>(value >> (8 * i) & 0xFF);
}

struct LocalEntry {
  std::string name;
  size_t header = 0, data = 0;
  uint16_t method = 0;
};

// The first local header whose name contains `part` (local headers come before the directory).
LocalEntry local_entry(const std::string& bytes, const std::string& part) {
  for (size_t at = bytes.find("PK\3\4"); at != std::string::npos; at = bytes.find("PK\3\4", at + 4)) {
    const size_t name_bytes = le(bytes, at + 26, 2), extra_bytes = le(bytes, at + 28, 2);
    const std::string name = bytes.substr(at + 30, name_bytes);
    if (name.find(part) != std::string::npos)
      return {name, at, at + 30 + name_bytes + extra_bytes, static_cast<uint16_t>(le(bytes, at + 8, 2))};
  }
  ADD_FAILURE() << "no entry named like '" << part << "'";
  return {};
}

// The central directory record of the entry named `name`.
size_t central_record(const std::string& bytes, const std::string& name) {
  const std::string signature("PK\1\2", 4);
  for (size_t at = bytes.rfind(signature); at != std::string::npos; at = bytes.rfind(signature, at - 1)) {
    if (bytes.compare(at + 46, name.size(), name) == 0 && le(bytes, at + 28, 2) == name.size()) return at;
    if (at == 0) break;
  }
  ADD_FAILURE() << "no central record for '" << name << "'";
  return 0;
}

class ZipCheckTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(QWM_BINARY_DIR) / "test_models_tmp" /
           ::testing::UnitTest::GetInstance()->current_test_info()->name();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    valid_ = path("checkpoint.pt");
    torch::serialize::OutputArchive archive;
    archive.write("weights", torch::full({4096}, 1.25f));
    archive.write("steps", torch::arange(10));
    archive.save_to(valid_);
    bytes_ = read_bytes(valid_);
  }
  // A TorchScript module whose code is long enough for LibTorch to deflate its code/ records.
  std::string write_torchscript() const {
    torch::jit::Module module("Export");
    module.register_parameter("scale", torch::ones({8}), false);
    std::string body = "def forward(self, x):\n    y = x * self.scale\n";
    for (int i = 0; i < 40; ++i) body += "    y = y + x * " + std::to_string(i) + ".0\n";
    module.define(body + "    return y\n");
    module.save(path("export.pt"));
    return path("export.pt");
  }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  std::string damaged(const std::string& bytes) const {
    write_bytes(path("damaged.pt"), bytes);
    return path("damaged.pt");
  }
  fs::path dir_;
  std::string valid_, bytes_;
};

// `file` is refused with one line naming it and containing every one of `needles`.
void expect_damaged(const std::string& file, const std::vector<std::string>& needles) {
  try {
    check_zip_file(file);
    ADD_FAILURE() << "'" << file << "' passed the check";
  } catch (const ZipCheckError& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.find('\n'), std::string::npos) << "one line: " << message;
    EXPECT_EQ(message.rfind("'" + file + "' is corrupt: ", 0), 0u) << message;
    for (const auto& needle : needles) EXPECT_NE(message.find(needle), std::string::npos) << message;
  }
}

TEST_F(ZipCheckTest, AValidArchiveWrittenByLibTorchPasses) {
  const ZipSummary summary = check_zip_file(valid_);
  EXPECT_GE(summary.entries, 4u);  // two tensors, data.pkl, version, code
  EXPECT_GE(summary.pickles, 1u);  // data.pkl, walked (models/pickle_check.h)
  EXPECT_GT(summary.data_bytes, 4096u * 4u);
  torch::serialize::InputArchive archive;
  load_checked_archive(archive, valid_);        // and LibTorch reads it afterwards
  torch::Tensor weights;
  archive.read("weights", weights);
  EXPECT_TRUE(torch::equal(weights, torch::full({4096}, 1.25f)));
}

TEST_F(ZipCheckTest, AValidTorchScriptExportWithDeflatedCodePasses) {
  const std::string file = write_torchscript();
  EXPECT_GE(check_zip_file(file).deflated_entries, 1u);  // inflated to be checked
  torch::jit::Module loaded = load_checked_torchscript(file);
  EXPECT_TRUE(torch::allclose(loaded.forward({torch::ones({8})}).toTensor(), torch::full({8}, 1.0f + 780.0f)));
}

TEST_F(ZipCheckTest, AnArchiveInMemoryPasses) {
  const std::vector<char> payload = torch::pickle_save(c10::IValue(torch::ones({3})));
  EXPECT_GE(check_zip_bytes(payload.data(), payload.size(), "payload").entries, 2u);
}

TEST_F(ZipCheckTest, OneFlippedByteInsideAStoredEntryNamesThatEntry) {
  const std::string pattern(reinterpret_cast<const char*>(torch::full({4}, 1.25f).data_ptr<float>()), 16);
  const size_t at = bytes_.find(pattern);
  ASSERT_NE(at, std::string::npos);
  std::string bytes = bytes_;
  bytes[at + 4000] ^= 0x10;
  const LocalEntry entry = local_entry(bytes_, "/data/");
  ASSERT_LT(entry.data, at + 4000);
  expect_damaged(damaged(bytes), {"zip entry '" + entry.name + "'", "CRC-32 mismatch"});
}

TEST_F(ZipCheckTest, OneFlippedByteInsideADeflatedCodeRecordNamesThatEntry) {
  const std::string exported = read_bytes(write_torchscript());
  const LocalEntry code = local_entry(exported, "/code/");
  ASSERT_EQ(code.method, 8) << "LibTorch deflates the code records of this export";
  std::string bytes = exported;
  bytes[code.data + 10] ^= 0x01;
  expect_damaged(damaged(bytes), {"zip entry '" + code.name + "'"});
}

TEST_F(ZipCheckTest, ATruncatedFileIsRefused) {
  expect_damaged(damaged(bytes_.substr(0, bytes_.size() / 2)), {"no end-of-central-directory record"});
  expect_damaged(damaged(bytes_.substr(0, bytes_.size() - 1)), {"no end-of-central-directory record"});
  expect_damaged(damaged(bytes_.substr(0, 10)), {"10 bytes are too few"});
}

TEST_F(ZipCheckTest, AnotherKindOfFileIsNotAZipArchive) {
  const std::string file = damaged("QWMMODEL1\n" + std::string(100, ' '));
  try {
    check_zip_file(file);
    ADD_FAILURE() << "a model file passed as a zip archive";
  } catch (const ZipCheckError& e) {
    EXPECT_TRUE(e.not_a_zip());
    EXPECT_EQ(std::string(e.what()), "'" + file + "' is not a zip archive: it starts with 'QWMM', not with a zip local header");
  }
}

TEST_F(ZipCheckTest, AnEmptyFileIsRefused) { expect_damaged(damaged(""), {"the file is empty"}); }

TEST_F(ZipCheckTest, AnEntrySizeLargerThanTheFileIsRefusedBeforeAnyAllocation) {
  const LocalEntry entry = local_entry(bytes_, "/data/");
  std::string bytes = bytes_;
  const size_t record = central_record(bytes, entry.name);
  put_le(bytes, record + 20, 0xFFFFFFF0u, 4);  // 4 GB, as the fuzz finding's zip directory claimed
  put_le(bytes, record + 24, 0xFFFFFFF0u, 4);
  expect_damaged(damaged(bytes), {"zip entry '" + entry.name + "'", "4294967280 bytes", "run past"});
}

TEST_F(ZipCheckTest, ACentralDirectoryOffsetOutOfRangeIsRefused) {
  std::string bytes = bytes_;
  const size_t zip64_end = bytes.rfind("PK\6\6");
  ASSERT_NE(zip64_end, std::string::npos) << "LibTorch writes a zip64 end record";
  put_le(bytes, zip64_end + 48, bytes.size() + 100, 8);
  put_le(bytes, bytes.rfind("PK\5\6") + 16, 0xFFFFFFFFu, 4);
  expect_damaged(damaged(bytes), {"central directory (offset " + std::to_string(bytes.size() + 100)});
}

TEST_F(ZipCheckTest, EndRecordsThatDisagreeAreRefused) {
  std::string bytes = bytes_;
  put_le(bytes, bytes.rfind("PK\5\6") + 16, 12345, 4);
  expect_damaged(damaged(bytes), {"disagree on the central directory's offset"});
}

TEST_F(ZipCheckTest, ACompressionMethodLibTorchCannotReadIsRefused) {
  const LocalEntry entry = local_entry(bytes_, "/data/");
  std::string bytes = bytes_;
  put_le(bytes, central_record(bytes, entry.name) + 10, 12, 2);  // bzip2
  expect_damaged(damaged(bytes), {"zip entry '" + entry.name + "'", "compression method 12"});
}

TEST_F(ZipCheckTest, ALocalHeaderOffsetIntoTheDirectoryIsRefused) {
  const LocalEntry entry = local_entry(bytes_, "/data/");
  std::string bytes = bytes_;
  put_le(bytes, central_record(bytes, entry.name) + 42, entry.header + 1, 4);
  expect_damaged(damaged(bytes), {"zip entry '" + entry.name + "'", "no local header"});
}

TEST_F(ZipCheckTest, ALocalHeaderWithAnEmptyNameIsRefused) {  // a zero-byte read, found by fuzz_checkpoint
  const LocalEntry entry = local_entry(bytes_, "/data/");
  std::string bytes = bytes_;
  put_le(bytes, entry.header + 26, 0, 2);
  expect_damaged(damaged(bytes), {"zip entry '" + entry.name + "'", "its local header names it ''"});
  EXPECT_THROW(check_zip_bytes(bytes.data(), bytes.size(), "payload"), ZipCheckError);  // in memory too
}

TEST_F(ZipCheckTest, AnOpenFailureNamesTheFile) {
  try {
    check_zip_file(path("missing.pt"));
    ADD_FAILURE() << "a missing file passed";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("missing.pt"), std::string::npos) << e.what();
  }
}

// The fuzz reproducers of tests/fuzz/corpus/fuzz_checkpoint/crash_libtorch_*: byte 0 picks the
// fuzz target's reader, the rest is the file (tests/fuzz/fuzz_checkpoint.cpp).
std::string reproducer(const std::string& name) {
  const std::string bytes = read_bytes(std::string(QWM_SOURCE_DIR) + "/tests/fuzz/corpus/fuzz_checkpoint/" + name);
  EXPECT_GT(bytes.size(), 1u) << name;
  return bytes.empty() ? bytes : bytes.substr(1);
}

uint64_t fnv1a64(const std::string& data) {
  uint64_t hash = 1469598103934665603ULL;
  for (const unsigned char c : data) hash = (hash ^ c) * 1099511628211ULL;
  return hash;
}

// A model checkpoint whose header is given the size and checksum of the payload after it, as the
// fuzz target's QWM_FUZZ_REPAIR=1 does: a crafted file that reaches the payload's zip.
std::string with_repaired_header(const std::string& file) {
  const size_t first = file.find('\n'), second = file.find('\n', first + 1);
  const size_t length = std::stoul(file.substr(first + 1, second - first - 1));
  const std::string payload = file.substr(second + 1 + length + 1);
  nlohmann::json header = nlohmann::json::parse(file.substr(second + 1, length));
  char checksum[17];
  std::snprintf(checksum, sizeof(checksum), "%016llx", static_cast<unsigned long long>(fnv1a64(payload)));
  header["payload_bytes"] = payload.size();
  header["payload_fnv1a64"] = std::string(checksum);
  const std::string text = header.dump();
  return file.substr(0, first + 1) + std::to_string(text.size()) + "\n" + text + "\n" + payload;
}

TEST_F(ZipCheckTest, TheDamagedRunCheckpointReproducersAreOneLineNamingAnEntry) {
  expect_damaged(damaged(reproducer("crash_libtorch_script_type_parser_segv")), {"zip entry 20 of 90"});
  expect_damaged(damaged(reproducer("crash_run_folder_torchscript_error_escapes")), {"zip entry "});
}

TEST_F(ZipCheckTest, TheFourGigabyteEntryReproducerIsOneLineNamingAnEntry) {
  const std::string file = path("critic.qwm");
  write_bytes(file, with_repaired_header(reproducer("crash_libtorch_zip_size_4gb_allocation")));
  try {
    load_critic_ensemble(file);
    ADD_FAILURE() << "the reproducer loaded";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    EXPECT_NE(message.find("model checkpoint '" + file + "' is corrupt: tensor data (a zip archive): zip entry "
                           "'archive/data.pkl' (7 of 8): CRC-32 mismatch"),
              std::string::npos) << message;
  }
}

// The payload's data.pkl given back its CRC-32s (local data descriptor and central directory): a
// crafted file, not a damaged one, which the zip check alone lets through.
std::string with_recomputed_pickle_crc(const std::string& file) {
  const size_t first = file.find('\n'), second = file.find('\n', first + 1);
  const size_t payload_at = second + 1 + std::stoul(file.substr(first + 1, second - first - 1)) + 1;
  std::string payload = file.substr(payload_at);
  const LocalEntry pickle = local_entry(payload, "data.pkl");
  const size_t record = central_record(payload, pickle.name);
  const uint32_t size = le(payload, record + 20, 4);
  const auto crc = static_cast<uint32_t>(crc32(0L, reinterpret_cast<const Bytef*>(payload.data() + pickle.data), size));
  put_le(payload, record + 16, crc, 4);
  EXPECT_EQ(payload.compare(pickle.data + size, 4, "PK\7\10"), 0) << "LibTorch writes a data descriptor";
  put_le(payload, pickle.data + size + 4, crc, 4);
  return file.substr(0, payload_at) + payload;
}

TEST_F(ZipCheckTest, TheFourGigabyteReproducerWithItsCrcRecomputedIsRefusedByThePickleWalk) {
  const std::string file = path("critic.qwm");
  write_bytes(file, with_repaired_header(with_recomputed_pickle_crc(reproducer("crash_libtorch_zip_size_4gb_allocation"))));
  try {
    load_critic_ensemble(file);
    ADD_FAILURE() << "the crafted reproducer loaded";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    EXPECT_NE(message.find("zip entry 'archive/data.pkl' (7 of 8): pickle byte "), std::string::npos) << message;
    EXPECT_NE(message.find("more bytes, the pickle has"), std::string::npos) << message;
  }
}

}  // namespace
}  // namespace qwm::models
