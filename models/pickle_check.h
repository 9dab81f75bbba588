#pragma once
// Our own walk of a LibTorch archive's pickles (data.pkl, constants.pkl, code/*.debug_pkl) before
// LibTorch's unpickler reads them (docs/reliability.md, "Checked pickles"). LibTorch 1.13's
// unpickler trusts the pickle: a string length is allocated before it is read (a crafted 4-byte
// length asks for 4 GB), a memo index is allocated up to, a pop on an empty stack or a tuple
// below its mark is undefined behaviour, and a tensor's storage size, offset, sizes and strides
// are taken as written, so a view can reach past the bytes its storage record holds. This walk
// runs the same stack machine on values reduced to what those checks need, and refuses a pickle
// that would reach any of them, naming the byte offset. It accepts exactly the opcodes LibTorch
// 1.13 reads (protocol 2); anything else LibTorch would refuse too.
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>

namespace qwm::models {

// A pickle above this size is refused (LibTorch's pickles hold names and shapes, not tensor data).
inline constexpr uint64_t kMaxPickleBytes = uint64_t{64} << 20;

struct PickleError : std::runtime_error {
  using std::runtime_error::runtime_error;  // "pickle byte 112: ..."
};

// The size in bytes of the storage record a persistent id names (key "0" of data.pkl is the
// record "<folder>/data/0"), or nullopt when the archive has no such record (LibTorch then
// refuses the pickle itself).
using StorageRecordBytes = std::function<std::optional<uint64_t>(const std::string& key)>;

// Throws PickleError for a pickle LibTorch could not read safely.
void check_pickle(const uint8_t* data, size_t size, const StorageRecordBytes& record_bytes);

}  // namespace qwm::models
