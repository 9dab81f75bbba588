#include "models/pickle_check.h"

#include <c10/core/ScalarType.h>
#include <fmt/format.h>

#include <memory>
#include <vector>

// The opcodes and what LibTorch 1.13's Unpickler does with each: torch/csrc/jit/serialization/
// unpickler.cpp (readInstruction, readGlobal, rebuildTensor). docs/reliability.md, "Checked pickles".

namespace qwm::models {

namespace {

// Far beyond what LibTorch's writer puts on the stack or in the memo (a few entries per tensor),
// and small enough that the walk's own memory stays bounded (tens of MB).
constexpr size_t kMaxValues = size_t{1} << 20;

enum class Kind : uint8_t { Int, Float, Bool, None, Str, Tuple, List, Dict, Tensor, Other };

// A pickle value, reduced to what the checks read: an integer, a string, a tuple's items, or a
// tensor's storage (bytes and element size).
struct Value {
  Kind kind = Kind::Other;
  int64_t number = 0;                              // Int
  std::shared_ptr<const std::string> text;         // Str
  std::shared_ptr<const std::vector<Value>> items;  // Tuple
  uint64_t storage_bytes = 0;                      // Tensor
  uint64_t element_bytes = 0;                      // Tensor
};

Value of_kind(Kind kind) {
  Value v;
  v.kind = kind;
  return v;
}
Value integer(int64_t n) {
  Value v = of_kind(Kind::Int);
  v.number = n;
  return v;
}

enum class Global { RebuildTensor, OrderedDict, Other };

// The element size of the scalar type named by a `torch.<Name>Storage` global, 0 if none.
uint64_t element_bytes_of_storage(const std::string& name, int64_t& scalar_type) {
#define QWM_STORAGE_TYPE(_, type_name)                                 \
  if (name == #type_name "Storage") {                                  \
    scalar_type = static_cast<int64_t>(c10::ScalarType::type_name);    \
    return c10::elementSize(c10::ScalarType::type_name);               \
  }
  AT_FORALL_SCALAR_TYPES_WITH_COMPLEX_AND_QINTS(QWM_STORAGE_TYPE)
#undef QWM_STORAGE_TYPE
  return 0;
}

class Walker {
 public:
  Walker(const uint8_t* data, size_t size, const StorageRecordBytes& record_bytes)
      : data_(data), size_(size), record_bytes_(record_bytes) {}

  void run() {
    if (next() != 0x80 || next() != 2) fail("it does not start as a protocol-2 pickle (PROTO 2)");
    while (step()) {
    }
  }

 private:
  // ---- reading ----
  [[noreturn]] void fail(const std::string& what) const { throw PickleError(fmt::format("pickle byte {}: {}", opcode_at_, what)); }
  void need(uint64_t n) const {
    if (n > size_ - at_) fail(fmt::format("it needs {} more bytes, the pickle has {} left", n, size_ - at_));
  }
  uint8_t next() {
    need(1);
    return data_[at_++];
  }
  uint64_t little_endian(size_t n) {
    need(n);
    uint64_t value = 0;
    for (size_t i = 0; i < n; ++i) value |= uint64_t{data_[at_ + i]} << (8 * i);
    at_ += n;
    return value;
  }
  std::string bytes(uint64_t n) {
    need(n);
    std::string text(reinterpret_cast<const char*>(data_ + at_), static_cast<size_t>(n));
    at_ += static_cast<size_t>(n);
    return text;
  }
  std::string line() {
    for (size_t end = at_; end < size_; ++end)
      if (data_[end] == '\n') {
        std::string text = bytes(end - at_);
        ++at_;
        return text;
      }
    fail("a GLOBAL name has no end of line before the pickle ends");
  }

  // ---- the stack ----
  void push(Value v) {
    if (stack_.size() >= kMaxValues) fail(fmt::format("the stack grows past {} values", kMaxValues));
    stack_.push_back(std::move(v));
  }
  void need_values(size_t n) const {
    if (stack_.size() < n) fail(fmt::format("it takes {} values from a stack of {}", n, stack_.size()));
  }
  Value pop() {
    need_values(1);
    Value v = std::move(stack_.back());
    stack_.pop_back();
    return v;
  }
  // The values above the last MARK, which is removed; they stay on the stack.
  size_t pop_mark() {
    if (marks_.empty()) fail("it closes a MARK that was never set");
    const size_t start = marks_.back();
    marks_.pop_back();
    if (start > stack_.size()) fail("the values of its MARK were taken from the stack before it");
    return start;
  }
  void tuple_from(size_t start) {
    auto items = std::make_shared<std::vector<Value>>(stack_.begin() + static_cast<std::ptrdiff_t>(start), stack_.end());
    stack_.resize(start);
    Value v = of_kind(Kind::Tuple);
    v.items = std::move(items);
    push(std::move(v));
  }
  void tuple_of(size_t n) {
    need_values(n);
    tuple_from(stack_.size() - n);
  }
  void pairs_from(size_t start, bool into_dict_below) {
    if ((stack_.size() - start) % 2 != 0) fail("a dict's keys and values do not pair up");
    if (into_dict_below && start == 0) fail("SETITEMS has no dict below its MARK");
    stack_.resize(start);
  }
  void memo_put(uint64_t id) {
    need_values(1);
    if (id > memo_.size() || id >= kMaxValues)
      fail(fmt::format("memo index {} skips ahead of the {} entries stored so far", id, memo_.size()));
    if (id == memo_.size()) memo_.emplace_back();
    memo_[static_cast<size_t>(id)] = stack_.back();
  }
  void memo_get(uint64_t id) {
    if (id >= memo_.size() || !memo_[static_cast<size_t>(id)])
      fail(fmt::format("memo index {} was never stored", id));
    push(*memo_[static_cast<size_t>(id)]);
  }

  // ---- what LibTorch builds ----
  void global() {
    const std::string module = line(), name = line();
    if (module == "torch") {
      int64_t scalar_type = 0;
      if (const uint64_t element = element_bytes_of_storage(name, scalar_type)) {
        Value v = integer(scalar_type);
        v.element_bytes = element;  // remembers that this integer names a storage type
        push(std::move(v));
        return;
      }
    }
    if (module == "torch._utils" && name == "_rebuild_sparse_tensor")
      fail("a sparse tensor, which LibTorch 1.13 rebuilds without checking its indices");
    const bool tensor = module == "torch._utils" && (name == "_rebuild_tensor_v2" || name == "_rebuild_qtensor");
    globals_.push_back(tensor ? Global::RebuildTensor
                              : (module == "collections" && name == "OrderedDict" ? Global::OrderedDict : Global::Other));
    push(integer(static_cast<int64_t>(globals_.size() - 1)));
  }
  // REDUCE and BUILD: <global index> <argument> -> what the global makes of the argument.
  void call_global() {
    need_values(2);
    const Value argument = pop(), index = pop();
    if (index.kind != Kind::Int || index.number < 0 || static_cast<size_t>(index.number) >= globals_.size())
      fail("REDUCE or BUILD without a GLOBAL below its argument");
    switch (globals_[static_cast<size_t>(index.number)]) {
      case Global::RebuildTensor: push(rebuilt_tensor(argument)); break;
      case Global::OrderedDict: push(of_kind(Kind::None)); break;
      case Global::Other: push(of_kind(Kind::Other)); break;
    }
  }
  static const std::vector<Value>& items_of(const Value& v) {
    static const std::vector<Value> none;
    return v.kind == Kind::Tuple ? *v.items : none;
  }
  // BINPERSID ('storage', <storage type>, key, location, numel): the storage record's bytes must
  // hold numel elements (LibTorch sizes the storage from numel, not from the record).
  Value storage(const Value& id) {
    const auto& a = items_of(id);
    if (a.size() < 5 || a[0].kind != Kind::Str || *a[0].text != "storage" || a[1].kind != Kind::Int ||
        a[1].element_bytes == 0 || a[2].kind != Kind::Str || a[3].kind != Kind::Str || a[4].kind != Kind::Int)
      fail("a persistent id that is not ('storage', <a torch storage type>, key, location, numel)");
    const auto& key = *a[2].text;
    const int64_t numel = a[4].number;
    const uint64_t element = a[1].element_bytes;
    if (numel < 0) fail(fmt::format("storage '{}' has {} elements", key, numel));
    const auto record = numel > 0 ? record_bytes_(key) : std::optional<uint64_t>(0);
    if (record && static_cast<uint64_t>(numel) > *record / element)
      fail(fmt::format("storage '{}' claims {} elements of {} bytes, its record holds {} bytes", key, numel, element, *record));
    Value v = of_kind(Kind::Tensor);
    // No such record: LibTorch refuses the storage itself, so its views need no bound here.
    v.storage_bytes = record ? static_cast<uint64_t>(numel) * element : UINT64_MAX;
    v.element_bytes = element;
    return v;
  }
  // _rebuild_tensor_v2(storage, offset, sizes, strides, ...): the view must stay inside its storage.
  Value rebuilt_tensor(const Value& argument) {
    const auto& a = items_of(argument);
    if (a.size() < 4 || a[0].kind != Kind::Tensor || a[1].kind != Kind::Int || a[2].kind != Kind::Tuple ||
        a[3].kind != Kind::Tuple)
      fail("a tensor rebuilt from something other than (storage, offset, sizes, strides, ...)");
    const auto& sizes = *a[2].items;
    const auto& strides = *a[3].items;
    if (sizes.size() != strides.size()) fail("a tensor with a different number of sizes and strides");
    if (a[1].number < 0) fail(fmt::format("a tensor at storage offset {}", a[1].number));
    unsigned __int128 last = static_cast<uint64_t>(a[1].number);  // the view's last element
    bool empty = false;
    for (size_t d = 0; d < sizes.size(); ++d) {
      if (sizes[d].kind != Kind::Int || strides[d].kind != Kind::Int || sizes[d].number < 0 || strides[d].number < 0 ||
          sizes[d].number > (int64_t{1} << 48) || strides[d].number > (int64_t{1} << 48))
        fail("a tensor size or stride that is not an integer in [0, 2^48]");
      empty = empty || sizes[d].number == 0;
      last += static_cast<unsigned __int128>(sizes[d].number > 0 ? sizes[d].number - 1 : 0) *
              static_cast<uint64_t>(strides[d].number);
    }
    const uint64_t element = a[0].element_bytes;
    if (!empty && (last + 1) * element > a[0].storage_bytes)
      fail(fmt::format("a tensor view reaches byte {} of a storage of {} bytes", static_cast<uint64_t>((last + 1) * element),
                       a[0].storage_bytes));
    return a[0];
  }

  // One opcode; false after STOP.
  bool step() {
    opcode_at_ = at_;
    const uint8_t op = next();
    switch (op) {
      case '.': return false;                                                   // STOP
      case '(':                                                                 // MARK
        if (marks_.size() >= kMaxValues) fail(fmt::format("more than {} open MARKs", kMaxValues));
        marks_.push_back(stack_.size());
        break;
      case ']': case '}': push(of_kind(op == ']' ? Kind::List : Kind::Dict)); break;  // EMPTY_LIST, EMPTY_DICT
      case ')': tuple_of(0); break;                                             // EMPTY_TUPLE
      case 'N': push(of_kind(Kind::None)); break;                               // NONE
      case 0x88: case 0x89: push(of_kind(Kind::Bool)); break;                   // NEWTRUE, NEWFALSE
      case 'K': push(integer(static_cast<int64_t>(little_endian(1)))); break;   // BININT1
      case 'M': push(integer(static_cast<int64_t>(little_endian(2)))); break;   // BININT2
      case 'J': push(integer(static_cast<int32_t>(little_endian(4)))); break;   // BININT
      case 0x8a:                                                                // LONG1
        if (next() != 8) fail("LONG1 of a length other than 8 (LibTorch reads only those)");
        push(integer(static_cast<int64_t>(little_endian(8))));
        break;
      case 'G': little_endian(8); push(of_kind(Kind::Float)); break;            // BINFLOAT
      case 'X': {                                                               // BINUNICODE
        Value v = of_kind(Kind::Str);
        v.text = std::make_shared<const std::string>(bytes(little_endian(4)));
        push(std::move(v));
        break;
      }
      case 't': tuple_from(pop_mark()); break;                                  // TUPLE
      case 0x85: case 0x86: case 0x87: tuple_of(op - 0x84u); break;             // TUPLE1..3
      case 'l': stack_.resize(pop_mark()); push(of_kind(Kind::List)); break;    // LIST
      case 'e': {                                                               // APPENDS
        const size_t start = pop_mark();
        if (start == 0) fail("APPENDS has no list below its MARK");
        stack_.resize(start);
        break;
      }
      case 'd': { const size_t start = pop_mark(); pairs_from(start, false); push(of_kind(Kind::Dict)); break; }  // DICT
      case 'u': pairs_from(pop_mark(), true); break;                            // SETITEMS
      case 'q': memo_put(little_endian(1)); break;                              // BINPUT
      case 'r': memo_put(little_endian(4)); break;                              // LONG_BINPUT
      case 'h': memo_get(little_endian(1)); break;                              // BINGET
      case 'j': memo_get(little_endian(4)); break;                              // LONG_BINGET
      case 'c': global(); break;                                                // GLOBAL
      case 0x81: pop(); break;                                                  // NEWOBJ
      case 'b': case 'R': call_global(); break;                                 // BUILD, REDUCE
      case 'Q': push(storage(pop())); break;                                    // BINPERSID
      default: fail(fmt::format("opcode 0x{:02x} is not one LibTorch 1.13 reads", op));
    }
    return true;
  }

  const uint8_t* data_;
  size_t size_, at_ = 0, opcode_at_ = 0;
  const StorageRecordBytes& record_bytes_;
  std::vector<Value> stack_;
  std::vector<size_t> marks_;
  std::vector<std::optional<Value>> memo_;
  std::vector<Global> globals_;
};

}  // namespace

void check_pickle(const uint8_t* data, size_t size, const StorageRecordBytes& record_bytes) {
  if (size > kMaxPickleBytes) throw PickleError(fmt::format("a pickle of {} bytes (at most {} are read)", size, kMaxPickleBytes));
  Walker(data, size, record_bytes).run();
}

}  // namespace qwm::models
