// models/pickle_check.h: a pickle is walked as LibTorch 1.13's unpickler would read it, and
// refused where that unpickler would allocate what a number asks for, leave its stack, or build a
// tensor view past its storage (docs/reliability.md, "Checked pickles"). Each toy pickle below is
// written opcode by opcode, so what it asks for is known by hand.
#include <gtest/gtest.h>
#include <optional>
#include <string>

#include "models/pickle_check.h"

namespace qwm::models {
namespace {

const std::string kStart("\x80\x02", 2);  // PROTO 2
const std::string kStop(".");

std::string u32(uint32_t v) {
  std::string b(4, '\0');
  for (int i = 0; i < 4; ++i) b[static_cast<size_t>(i)] = static_cast<char>(v >> (8 * i) & 0xFF);
  return b;
}
std::string unicode(const std::string& text) { return "X" + u32(static_cast<uint32_t>(text.size())) + text; }
std::string int1(uint8_t v) { return std::string("K") + static_cast<char>(v); }

// ('storage', torch.FloatStorage, key, 'cpu', numel) as a persistent id (BINPERSID).
std::string float_storage(const std::string& key, uint8_t numel) {
  return "(" + unicode("storage") + "ctorch\nFloatStorage\n" + unicode(key) + unicode("cpu") + int1(numel) + "tQ";
}
// _rebuild_tensor_v2(storage, offset, (sizes), (strides), False, OrderedDict()) by REDUCE.
std::string rebuilt(const std::string& storage, uint8_t offset, uint8_t size, uint8_t stride) {
  return "ctorch._utils\n_rebuild_tensor_v2\n(" + storage + int1(offset) + int1(size) + "\x85" + int1(stride) +
         "\x85\x89" + "ccollections\nOrderedDict\n)R" + "tR";
}

// Record "0" holds 16 bytes: four floats.
std::optional<uint64_t> records(const std::string& key) {
  if (key == "0") return 16;
  return std::nullopt;
}

void expect_refused(const std::string& pickle, const std::string& words) {
  try {
    check_pickle(reinterpret_cast<const uint8_t*>(pickle.data()), pickle.size(), records);
    ADD_FAILURE() << "accepted; expected: " << words;
  } catch (const PickleError& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.rfind("pickle byte ", 0), 0u) << message;
    EXPECT_NE(message.find(words), std::string::npos) << message;
  }
}

void expect_accepted(const std::string& pickle) {
  EXPECT_NO_THROW(check_pickle(reinterpret_cast<const uint8_t*>(pickle.data()), pickle.size(), records));
}

TEST(PickleCheck, WhatLibTorchWritesPasses) {
  expect_accepted(kStart + "}" + kStop);
  expect_accepted(kStart + "}(" + unicode("w") + rebuilt(float_storage("0", 4), 0, 4, 1) + "u" + kStop);
  expect_accepted(kStart + rebuilt(float_storage("0", 4), 1, 3, 1) + kStop);  // a view ending at the last float
  expect_accepted(kStart + rebuilt(float_storage("0", 4), 0, 2, 2) + std::string("q\x00h\x00\x86", 5) + kStop);  // memo put, get
  expect_accepted(kStart + rebuilt(float_storage("7", 0), 0, 0, 1) + kStop);  // empty: no record is read
}

TEST(PickleCheck, AStringLongerThanThePickleIsRefusedBeforeItIsAllocated) {
  // The 4 GB fuzz reproducer's damage: a BINUNICODE length of 0xf69a91xx.
  expect_refused(kStart + "X" + u32(0xF69A9100u) + "net" + kStop, "pickle byte 2: it needs 4137324800 more bytes");
}

TEST(PickleCheck, TakingFromAnEmptyStackIsRefused) {
  expect_refused(kStart + "\x85" + kStop, "it takes 1 values from a stack of 0");         // TUPLE1
  expect_refused(kStart + "N\x81\x81" + kStop, "it takes 1 values from a stack of 0");    // NEWOBJ twice
  expect_refused(kStart + "NR" + kStop, "it takes 2 values from a stack of 1");           // REDUCE
  expect_refused(kStart + "t" + kStop, "a MARK that was never set");                      // TUPLE without MARK
  expect_refused(kStart + "N(\x81t" + kStop, "taken from the stack before it");  // a TUPLE below its MARK
  expect_refused(kStart + "(NNNd" + kStop, "do not pair up");                             // DICT of three values
}

TEST(PickleCheck, AMemoIndexThatSkipsAheadIsRefusedBeforeTheMemoGrows) {
  expect_refused(kStart + "Nr" + u32(4000000000u) + kStop, "memo index 4000000000 skips ahead of the 0 entries");
  expect_refused(kStart + "h\x03" + kStop, "memo index 3 was never stored");
}

TEST(PickleCheck, AStorageLargerThanItsRecordIsRefused) {
  expect_refused(kStart + rebuilt(float_storage("0", 5), 0, 5, 1) + kStop,
                 "storage '0' claims 5 elements of 4 bytes, its record holds 16 bytes");
}

TEST(PickleCheck, ATensorViewPastItsStorageIsRefused) {
  expect_refused(kStart + rebuilt(float_storage("0", 4), 1, 4, 1) + kStop, "reaches byte 20 of a storage of 16 bytes");
  expect_refused(kStart + rebuilt(float_storage("0", 4), 0, 3, 3) + kStop, "reaches byte 28");
}

TEST(PickleCheck, WhatLibTorchDoesNotReadIsRefused) {
  expect_refused("}" + kStop, "does not start as a protocol-2 pickle");
  expect_refused(std::string("\x80\x04}.", 4), "does not start as a protocol-2 pickle");
  expect_refused(kStart + "S'x'\n" + kStop, "opcode 0x53 is not one LibTorch 1.13 reads");  // STRING
  expect_refused(kStart + "ctorch\nFloatStorage", "no end of line");
  expect_refused(kStart + "}", "it needs 1 more bytes");  // no STOP
  expect_refused(kStart + "(" + unicode("storage") + int1(6) + unicode("0") + unicode("cpu") + int1(1) + "tQ" + kStop,
                 "not ('storage', <a torch storage type>");  // an integer where the storage type goes
}

}  // namespace
}  // namespace qwm::models
