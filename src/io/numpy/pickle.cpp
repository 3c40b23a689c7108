#include "io/numpy/pickle.h"

#include <algorithm>
#include <array>
#include <bit>
#include <map>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <variant>

#include <fmt/format.h>

#include "core/error.h"
#include "core/limits.h"
#include "core/mapped_file.h"
#include "io/numpy/npy.h"
#include "io/numpy/pickle_opcodes.h"

namespace fibertune::numpy {

namespace {

constexpr int kMaxProtocol = 5;
constexpr size_t kMaxQuoted = 100;

enum class Callable { kReconstruct, kNdarray, kDtype, kScalar };

struct AllowedGlobal {
  std::string_view module;
  std::string_view name;
  Callable callable;
};

constexpr std::array<AllowedGlobal, 6> kAllowedGlobals{{
    {"numpy.core.multiarray", "_reconstruct", Callable::kReconstruct},
    {"numpy._core.multiarray", "_reconstruct", Callable::kReconstruct},
    {"numpy", "ndarray", Callable::kNdarray},
    {"numpy", "dtype", Callable::kDtype},
    {"numpy.core.multiarray", "scalar", Callable::kScalar},
    {"numpy._core.multiarray", "scalar", Callable::kScalar},
}};

using Ref = size_t;  // index of a Node in Unpickler::nodes_

// An object under construction. The memo and the stack refer to nodes by index, so that a
// list or dict filled after it was memoized (as pickles always do) is seen filled everywhere.
struct Node {
  enum class Kind { kLeaf, kList, kTuple, kDict, kCallable, kDtype, kPendingArray, kObjectArray };

  Kind kind = Kind::kLeaf;
  PyValue leaf;                // Leaf: scalars, str, bytes and finished numeric arrays
  std::vector<Ref> items;      // List, Tuple, ObjectArray; Dict: key, value, key, value, ...
  std::vector<int64_t> shape;  // ObjectArray
  Callable callable = Callable::kNdarray;
  std::string typestr;    // Dtype: "f4", "O8", ...
  char byte_order = '=';  // Dtype, set by BUILD
};

// A dict key as a view into the node that holds it, for the index that finds repeated keys.
using KeyView = std::variant<int64_t, std::string_view>;

// What the pickle's decode budget is charged besides str, bytes and array payloads. One-byte
// opcodes (NONE, EMPTY_LIST, MEMOIZE) would otherwise each buy a node or a memo entry many
// times their size. Refs (8 bytes) on the stack and in containers are not charged: each is
// pushed by an opcode of at least one byte, so they stay within a small multiple of the input.
constexpr uint64_t kNodeCost = sizeof(Node);
constexpr uint64_t kMemoEntryCost =
    sizeof(std::pair<const uint64_t, Ref>) + 2 * sizeof(void*);  // + hash node link, bucket
constexpr uint64_t kDictIndexEntryCost =
    sizeof(std::pair<const KeyView, size_t>) + 4 * sizeof(void*);  // + tree node links, colour
constexpr std::string_view kConversion =
    "the unpickled values (shared references can expand to more than the pickle's size)";

std::string printable(std::string_view text) {
  std::string out;
  for (char c : text.substr(0, kMaxQuoted)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  return text.size() > kMaxQuoted ? out + "..." : out;
}

std::string allowed_list() {
  std::string out;
  for (size_t i = 0; i < kAllowedGlobals.size(); ++i) {
    if (i > 0) out += i + 1 == kAllowedGlobals.size() ? " and " : ", ";
    out += std::string(kAllowedGlobals[i].module) + "." + std::string(kAllowedGlobals[i].name);
  }
  return out;
}

class Unpickler {
 public:
  // `file_bytes`: the size of the file the pickle is in, which sets its decode budget.
  Unpickler(std::span<const std::byte> bytes, const std::string& label, uint64_t file_bytes)
      : bytes_(bytes), label_(label), budget_(label, file_bytes), max_depth_(limits().pickle_max_depth) {}

  PyValue run() {
    while (true) {
      opcode_offset_ = pos_;
      if (pos_ == bytes_.size()) error("truncated pickle (no STOP opcode)");
      const uint8_t code = u8();
      if (code == op::kStop) break;
      execute(code);
    }
    const Ref root = pop();
    Measurement measurement(nodes_.size());
    budget_.take(measure(root, 0, measurement), kConversion);
    return convert(root);
  }

 private:
  [[noreturn]] void error(const std::string& what) const {
    fail(label_, ": pickle offset ", opcode_offset_, ": ", what);
  }

  // Takes `bytes` from the decode budget before they are allocated while opcodes run; the
  // opcode's offset goes into the message only when it throws, keeping the common path cheap.
  void charge(uint64_t bytes, std::string_view what) {
    if (bytes <= budget_.left()) {
      budget_.take(bytes, what);
      return;
    }
    budget_.take(bytes, "pickle offset " + std::to_string(opcode_offset_) + ": " + std::string(what));
  }

  // --- reading the opcode stream -------------------------------------------------------

  std::span<const std::byte> take(uint64_t n) {
    if (n > bytes_.size() - pos_) error("truncated pickle");
    const auto out = bytes_.subspan(pos_, static_cast<size_t>(n));
    pos_ += static_cast<size_t>(n);
    return out;
  }
  uint64_t le(size_t width) {
    const auto field = take(width);
    uint64_t value = 0;
    for (size_t i = 0; i < width; ++i) value |= static_cast<uint64_t>(field[i]) << (8 * i);
    return value;
  }
  uint8_t u8() { return static_cast<uint8_t>(le(1)); }
  std::string text(uint64_t n) {
    const auto field = take(n);
    charge(field.size(), "a str");
    return std::string(reinterpret_cast<const char*>(field.data()), field.size());
  }
  std::string line() {
    const size_t start = pos_;
    while (pos_ < bytes_.size() && bytes_[pos_] != std::byte{'\n'}) ++pos_;
    if (pos_ == bytes_.size()) error("truncated pickle (GLOBAL name without newline)");
    std::string out(reinterpret_cast<const char*>(bytes_.data()) + start, pos_ - start);
    ++pos_;
    return out;
  }

  // --- the stack, marks and memo -------------------------------------------------------

  Ref make(Node node) {
    charge(kNodeCost, "a new object");
    nodes_.push_back(std::move(node));
    return nodes_.size() - 1;
  }
  Ref make_leaf(PyValue value) {
    Node node;
    node.leaf = std::move(value);
    return make(std::move(node));
  }
  Ref make_sequence(Node::Kind kind, std::vector<Ref> items) {
    Node node;
    node.kind = kind;
    node.items = std::move(items);
    return make(std::move(node));
  }
  void push(Ref ref) { stack_.push_back(ref); }
  // The stack above the innermost mark is all an opcode may touch, as in Python's unpickler.
  size_t floor() const { return marks_.empty() ? 0 : marks_.back(); }
  Ref pop() {
    if (stack_.size() <= floor()) error("pickle stack underflow");
    const Ref ref = stack_.back();
    stack_.pop_back();
    return ref;
  }
  Ref top() {
    if (stack_.size() <= floor()) error("pickle stack underflow");
    return stack_.back();
  }
  // Pops everything above the innermost mark, and the mark.
  std::vector<Ref> pop_to_mark() {
    if (marks_.empty()) error("pickle has no MARK to pop to");
    const size_t mark = marks_.back();
    marks_.pop_back();
    std::vector<Ref> items(stack_.begin() + static_cast<ptrdiff_t>(mark), stack_.end());
    stack_.resize(mark);
    return items;
  }
  std::vector<Ref> pop_n(size_t n) {
    std::vector<Ref> items(n);
    for (size_t i = n; i-- > 0;) items[i] = pop();
    return items;
  }
  void memo_put(uint64_t index) {
    const Ref ref = top();
    if (!memo_.contains(index)) charge(kMemoEntryCost, "a memo entry");
    memo_[index] = ref;
  }
  void memo_get(uint64_t index) {
    const auto found = memo_.find(index);
    if (found == memo_.end()) error("memo key " + std::to_string(index) + " was never stored");
    push(found->second);
  }

  Node& node_of_kind(Ref ref, Node::Kind kind, std::string_view what) {
    if (nodes_[ref].kind != kind) error(std::string("expected ") + std::string(what));
    return nodes_[ref];
  }
  const PyValue& leaf(Ref ref, std::string_view what) {
    if (nodes_[ref].kind != Node::Kind::kLeaf) error(std::string("expected ") + std::string(what));
    return nodes_[ref].leaf;
  }

  // --- opcodes -------------------------------------------------------------------------

  void execute(uint8_t code) {
    switch (code) {
      case op::kProto: {
        const int protocol = u8();
        if (protocol > kMaxProtocol) error("unsupported pickle protocol " + std::to_string(protocol));
        return;
      }
      case op::kFrame:
        // ref: PEP 3154 — frames only group opcodes for buffered reading; the content follows.
        if (le(8) > bytes_.size() - pos_) error("frame runs past the end of the pickle");
        return;
      case op::kMark: marks_.push_back(stack_.size()); return;
      case op::kPop: pop(); return;
      case op::kPopMark: pop_to_mark(); return;
      case op::kDup: push(top()); return;
      case op::kNone: push(make_leaf(PyValue())); return;
      case op::kNewTrue: push(make_leaf(true)); return;
      case op::kNewFalse: push(make_leaf(false)); return;
      case op::kBinInt: push(make_leaf(static_cast<int64_t>(static_cast<int32_t>(le(4))))); return;
      case op::kBinInt1: push(make_leaf(static_cast<int64_t>(le(1)))); return;
      case op::kBinInt2: push(make_leaf(static_cast<int64_t>(le(2)))); return;
      case op::kLong1: push(make_leaf(read_long(le(1)))); return;
      case op::kLong4: push(make_leaf(read_long(le(4)))); return;
      case op::kBinFloat: {
        // ref: pickletools BINFLOAT — an IEEE double in big-endian byte order.
        const auto field = take(8);
        uint64_t bits = 0;
        for (std::byte b : field) bits = (bits << 8) | static_cast<uint64_t>(b);
        push(make_leaf(std::bit_cast<double>(bits)));
        return;
      }
      case op::kShortBinUnicode: push(make_leaf(text(le(1)))); return;
      case op::kBinUnicode: push(make_leaf(text(le(4)))); return;
      case op::kBinUnicode8: push(make_leaf(text(le(8)))); return;
      case op::kShortBinBytes: push(make_leaf(read_bytes(le(1)))); return;
      case op::kBinBytes: push(make_leaf(read_bytes(le(4)))); return;
      case op::kBinBytes8:
      case op::kByteArray8: push(make_leaf(read_bytes(le(8)))); return;
      case op::kEmptyList: push(make_sequence(Node::Kind::kList, {})); return;
      case op::kEmptyTuple: push(make_sequence(Node::Kind::kTuple, {})); return;
      case op::kEmptyDict: push(make_sequence(Node::Kind::kDict, {})); return;
      case op::kList: push(make_sequence(Node::Kind::kList, pop_to_mark())); return;
      case op::kTuple: push(make_sequence(Node::Kind::kTuple, pop_to_mark())); return;
      case op::kTuple1: push(make_sequence(Node::Kind::kTuple, pop_n(1))); return;
      case op::kTuple2: push(make_sequence(Node::Kind::kTuple, pop_n(2))); return;
      case op::kTuple3: push(make_sequence(Node::Kind::kTuple, pop_n(3))); return;
      case op::kDict: {
        std::vector<Ref> items = pop_to_mark();
        if (items.size() % 2 != 0) error("DICT with an odd number of items");
        push(make_sequence(Node::Kind::kDict, std::move(items)));
        return;
      }
      case op::kAppend: {
        const Ref value = pop();
        node_of_kind(top(), Node::Kind::kList, "a list to APPEND to").items.push_back(value);
        return;
      }
      case op::kAppends: {
        const std::vector<Ref> values = pop_to_mark();
        auto& items = node_of_kind(top(), Node::Kind::kList, "a list to APPENDS to").items;
        items.insert(items.end(), values.begin(), values.end());
        return;
      }
      case op::kSetItem: {
        const std::vector<Ref> pair = pop_n(2);
        auto& items = node_of_kind(top(), Node::Kind::kDict, "a dict to SETITEM in").items;
        items.insert(items.end(), pair.begin(), pair.end());
        return;
      }
      case op::kSetItems: {
        const std::vector<Ref> pairs = pop_to_mark();
        if (pairs.size() % 2 != 0) error("SETITEMS with an odd number of items");
        auto& items = node_of_kind(top(), Node::Kind::kDict, "a dict to SETITEMS in").items;
        items.insert(items.end(), pairs.begin(), pairs.end());
        return;
      }
      case op::kBinPut: memo_put(le(1)); return;
      case op::kLongBinPut: memo_put(le(4)); return;
      case op::kMemoize: memo_put(memo_.size()); return;
      case op::kBinGet: memo_get(le(1)); return;
      case op::kLongBinGet: memo_get(le(4)); return;
      case op::kGlobal: {
        std::string module = line();
        std::string name = line();
        push(resolve_global(module, name));
        return;
      }
      case op::kStackGlobal: {
        const Ref name = pop();
        const Ref module = pop();
        if (!leaf(module, "a str module name").is<std::string>() ||
            !leaf(name, "a str global name").is<std::string>()) {
          error("STACK_GLOBAL needs two strings");
        }
        push(resolve_global(nodes_[module].leaf.as_str(), nodes_[name].leaf.as_str()));
        return;
      }
      case op::kReduce: {
        const Ref args = pop();
        const Ref callable = pop();
        push(reduce(node_of_kind(callable, Node::Kind::kCallable, "a callable to REDUCE").callable,
                    node_of_kind(args, Node::Kind::kTuple, "an argument tuple for REDUCE").items));
        return;
      }
      case op::kBuild: {
        const Ref state = pop();
        build(top(), state);
        return;
      }
      default: {
        std::string what = fmt::format("unsupported pickle opcode 0x{:x}", code);
        if (code >= 0x20 && code < 0x7f) what += fmt::format(" ('{}')", static_cast<char>(code));
        error(what + ": only the opcodes of plain data and NumPy arrays are allowed");
      }
    }
  }

  // ref: pickletools LONG1/LONG4 — little-endian two's complement of the given length.
  int64_t read_long(uint64_t size) {
    if (size > 8) error("integer of " + std::to_string(size) + " bytes does not fit in 64 bits");
    const auto field = take(size);
    uint64_t value = 0;
    for (size_t i = 0; i < field.size(); ++i) value |= static_cast<uint64_t>(field[i]) << (8 * i);
    if (size > 0 && size < 8 && (static_cast<uint8_t>(field[size - 1]) & 0x80)) {
      value |= ~uint64_t{0} << (8 * size);  // sign-extend
    }
    return static_cast<int64_t>(value);
  }

  PyBytes read_bytes(uint64_t size) {
    const auto field = take(size);
    charge(field.size(), "a bytes object");
    return PyBytes{std::vector<std::byte>(field.begin(), field.end())};
  }

  Ref resolve_global(const std::string& module, const std::string& name) {
    for (const AllowedGlobal& allowed : kAllowedGlobals) {
      if (allowed.module == module && allowed.name == name) {
        Node node;
        node.kind = Node::Kind::kCallable;
        node.callable = allowed.callable;
        return make(std::move(node));
      }
    }
    fail("refusing pickle global '", printable(module), ".", printable(name), "' in ", label_, ": only ",
         allowed_list(), " are allowed");
  }

  // `args` by reference: one memoized tuple may be handed to many REDUCEs.
  Ref reduce(Callable callable, const std::vector<Ref>& args) {
    switch (callable) {
      case Callable::kReconstruct: {
        // ref: numpy ndarray.__reduce__ — _reconstruct(ndarray, (0,), b'b'), then BUILD.
        if (args.size() != 3 || nodes_[args[0]].kind != Node::Kind::kCallable ||
            nodes_[args[0]].callable != Callable::kNdarray) {
          error("_reconstruct needs (numpy.ndarray, shape, typecode)");
        }
        Node node;
        node.kind = Node::Kind::kPendingArray;
        return make(std::move(node));
      }
      case Callable::kDtype: {
        // ref: numpy dtype.__reduce__ — dtype(typestr, align, copy), then BUILD sets the
        // byte order.
        if (args.empty() || !leaf(args[0], "a dtype name").is<std::string>()) {
          error("numpy.dtype needs a type string");
        }
        Node node;
        node.kind = Node::Kind::kDtype;
        node.typestr = nodes_[args[0]].leaf.as_str();
        return make(std::move(node));
      }
      case Callable::kScalar: {
        // ref: numpy scalar __reduce__ — scalar(dtype, raw bytes of one element).
        if (args.size() != 2) error("numpy scalar needs (dtype, bytes)");
        const Node& dtype = node_of_kind(args[0], Node::Kind::kDtype, "a dtype for a numpy scalar");
        const PyValue& data = leaf(args[1], "the bytes of a numpy scalar");
        if (!data.is<PyBytes>()) error("numpy scalar of an object dtype is not supported");
        return make_leaf(decode_array_data(numeric_dtype(dtype), {}, false, data.as_bytes().data, context(), budget_));
      }
      case Callable::kNdarray: break;
    }
    error("numpy.ndarray can only be rebuilt through _reconstruct");
  }

  void build(Ref target, Ref state_ref) {
    Node& node = nodes_[target];
    const std::vector<Ref>& state = node_of_kind(state_ref, Node::Kind::kTuple, "a state tuple for BUILD").items;
    if (node.kind == Node::Kind::kDtype) {
      // ref: numpy dtype.__setstate__ — (version, byteorder, subarray, names, fields, elsize,
      // alignment, flags[, metadata]).
      if (state.size() < 4 || !leaf(state[1], "a byte order").is<std::string>()) {
        error("malformed numpy.dtype state");
      }
      const std::string& order = nodes_[state[1]].leaf.as_str();
      if (order.size() != 1) error("malformed numpy.dtype byte order");
      if (!leaf(state[2], "no subarray").is_none() || !leaf(state[3], "no field names").is_none()) {
        error("structured and subarray dtypes are not supported");
      }
      nodes_[target].byte_order = order[0];
      return;
    }
    if (node.kind != Node::Kind::kPendingArray) error("BUILD is allowed only on numpy arrays and dtypes");
    // ref: numpy ndarray.__setstate__ — (version, shape, dtype, is_fortran, data); the
    // version is absent in old pickles.
    if (state.size() != 4 && state.size() != 5) error("malformed ndarray state");
    const size_t base = state.size() - 4;
    const std::vector<Ref>& dims = node_of_kind(state[base], Node::Kind::kTuple, "a shape tuple").items;
    check_ndim(dims.size(), context());
    std::vector<int64_t> shape;
    for (Ref dim : dims) {
      if (!leaf(dim, "an integer dimension").is<int64_t>()) error("shape must hold integers");
      shape.push_back(nodes_[dim].leaf.as_int());
    }
    const Node& dtype = node_of_kind(state[base + 1], Node::Kind::kDtype, "an ndarray dtype");
    const PyValue& fortran = leaf(state[base + 2], "an is_fortran flag");
    if (!fortran.is<bool>()) error("is_fortran must be a bool");
    const Ref data = state[base + 3];
    if (!dtype.typestr.empty() && dtype.typestr[0] == 'O') {
      const std::vector<Ref>& items =
          node_of_kind(data, Node::Kind::kList, "a list of elements for an object array").items;
      const int64_t numel = checked_numel(shape, 1, context());
      if (static_cast<uint64_t>(numel) != items.size()) {
        error("object array of shape " + shape_string(shape) + " holds " + std::to_string(items.size()) + " elements");
      }
      // A copy, charged: the list may be memoized and rebuilt into many arrays.
      charge(items.size() * sizeof(Ref), "an object array's elements");
      Node array;
      array.kind = Node::Kind::kObjectArray;
      array.items = fortran.as_bool() ? fortran_order_refs(items, shape) : items;
      array.shape = std::move(shape);
      nodes_[target] = std::move(array);
      return;
    }
    const PyValue& raw = leaf(data, "the bytes of an ndarray");
    if (!raw.is<PyBytes>()) error("ndarray data must be bytes");
    Array array = decode_array_data(numeric_dtype(dtype), std::move(shape), fortran.as_bool(), raw.as_bytes().data,
                                    context(), budget_);
    Node finished;
    finished.leaf = std::move(array);
    nodes_[target] = std::move(finished);
  }

  // The C-order permutation of object-array elements stored in Fortran order.
  static std::vector<Ref> fortran_order_refs(const std::vector<Ref>& items, const std::vector<int64_t>& shape) {
    std::vector<Ref> out;
    out.reserve(items.size());
    for_each_fortran_index(shape, [&](int64_t source) { out.push_back(items[static_cast<size_t>(source)]); });
    return out;
  }

  ParsedDescr numeric_dtype(const Node& dtype) { return parse_typestr(dtype.typestr, dtype.byte_order, context()); }

  std::string context() const { return label_ + ": pickle offset " + std::to_string(opcode_offset_); }

  // --- measuring the value tree -------------------------------------------------------
  //
  // Conversion copies a memoized value once per reference to it, which is how a small pickle
  // can stand for a huge tree (a chain of pairs doubles it at every level). So before anything
  // is copied, one pass over the object graph, memoized per node and so linear in nodes plus
  // references, finds cycles, measures the nesting depth and adds up what conversion will
  // allocate; the budget is charged that total up front.

  enum class Visit : uint8_t { kNew, kOnPath, kDone };
  // 17 bytes per node, a tenth of what making each node was charged.
  struct Measurement {
    explicit Measurement(size_t nodes) : visit(nodes, Visit::kNew), bytes(nodes), height(nodes) {}
    std::vector<Visit> visit;
    std::vector<uint64_t> bytes;   // Done: what converting the node allocates
    std::vector<uint64_t> height;  // Done: how many levels lie below it
  };

  static uint64_t saturating_add(uint64_t a, uint64_t b) { return a > UINT64_MAX - b ? UINT64_MAX : a + b; }

  static uint64_t payload_size(const PyValue& leaf) {
    if (const auto* text = std::get_if<std::string>(&leaf.variant())) return text->size();
    if (const auto* bytes = std::get_if<PyBytes>(&leaf.variant())) return bytes->data.size();
    if (const auto* array = std::get_if<Array>(&leaf.variant())) return array->bytes().size();
    return 0;
  }

  [[noreturn]] void fail_unfinished() const {
    fail(label_, ": pickle holds a bare numpy type, dtype or unfinished array");
  }

  [[noreturn]] void fail_depth() const {
    fail(label_, ": pickle nests deeper than ", max_depth_, " levels", limit_hint("pickle_max_depth"));
  }

  // The bytes converting `ref`, reached at `depth`, allocates: payloads, and each container's
  // slots (a value's slot is counted by its container, so the root's is not).
  uint64_t measure(Ref ref, uint64_t depth, Measurement& m) {
    if (depth > max_depth_) fail_depth();
    if (m.visit[ref] == Visit::kOnPath) fail(label_, ": pickle holds a reference cycle");
    if (m.visit[ref] == Visit::kDone) {
      if (m.height[ref] > max_depth_ - depth) fail_depth();
      return m.bytes[ref];
    }
    m.visit[ref] = Visit::kOnPath;
    const Node& node = nodes_[ref];
    uint64_t bytes = 0;
    uint64_t height = 0;
    const auto add_child = [&](Ref child) {
      bytes = saturating_add(bytes, measure(child, depth + 1, m));
      height = std::max(height, m.height[child] + 1);
    };
    switch (node.kind) {
      case Node::Kind::kLeaf: bytes = payload_size(node.leaf); break;
      case Node::Kind::kList:
      case Node::Kind::kTuple:
      case Node::Kind::kObjectArray:
        bytes = node.items.size() * sizeof(PyValue);
        for (Ref item : node.items) add_child(item);
        break;
      case Node::Kind::kDict:
        bytes = node.items.size() / 2 * (sizeof(PyDictEntry) + kDictIndexEntryCost);
        for (size_t i = 0; i + 1 < node.items.size(); i += 2) {
          const KeyView key = dict_key(node.items[i]);
          if (const auto* text = std::get_if<std::string_view>(&key)) {
            bytes = saturating_add(bytes, text->size());
          }
          add_child(node.items[i + 1]);
        }
        break;
      case Node::Kind::kCallable:
      case Node::Kind::kDtype:
      case Node::Kind::kPendingArray: fail_unfinished();
    }
    m.visit[ref] = Visit::kDone;
    m.bytes[ref] = bytes;
    m.height[ref] = height;
    return bytes;
  }

  // --- conversion to PyValue -----------------------------------------------------------
  //
  // measure() has found no cycle, no bad key and no excess depth, and charged the budget.

  std::vector<PyValue> convert_all(const std::vector<Ref>& refs) {
    std::vector<PyValue> out;
    out.reserve(refs.size());
    for (Ref ref : refs) out.push_back(convert(ref));
    return out;
  }

  PyValue convert(Ref ref) {
    const Node& node = nodes_[ref];
    switch (node.kind) {
      case Node::Kind::kLeaf: return node.leaf;
      case Node::Kind::kList: return PyList{convert_all(node.items)};
      case Node::Kind::kTuple: return PyTuple{convert_all(node.items)};
      case Node::Kind::kObjectArray: return PyObjectArray{node.shape, convert_all(node.items)};
      case Node::Kind::kDict: return convert_dict(node.items);
      case Node::Kind::kCallable:
      case Node::Kind::kDtype:
      case Node::Kind::kPendingArray: break;
    }
    fail_unfinished();
  }

  KeyView dict_key(Ref ref) const {
    const Node& node = nodes_[ref];
    if (node.kind == Node::Kind::kLeaf && node.leaf.is<std::string>()) return node.leaf.as_str();
    if (node.kind == Node::Kind::kLeaf && node.leaf.is<int64_t>()) return node.leaf.as_int();
    fail(label_, ": pickled dict key must be a str or an int");
  }

  static PyKey owned_key(const KeyView& key) {
    if (const auto* text = std::get_if<std::string_view>(&key)) return std::string(*text);
    return std::get<int64_t>(key);
  }

  PyDict convert_dict(const std::vector<Ref>& items) {
    PyDict dict;
    dict.entries.reserve(items.size() / 2);
    // Key -> position: a repeated key keeps its first position and takes the last value, as in
    // Python. An ordered map rather than a hash map, so that no choice of keys makes it slow;
    // its views point into nodes_, which outlives it.
    std::map<KeyView, size_t> index;
    for (size_t i = 0; i + 1 < items.size(); i += 2) {
      const KeyView key = dict_key(items[i]);
      PyValue value = convert(items[i + 1]);
      const auto [found, inserted] = index.try_emplace(key, dict.entries.size());
      if (inserted) {
        dict.entries.push_back({owned_key(key), std::move(value)});
      } else {
        dict.entries[found->second].value = std::move(value);
      }
    }
    return dict;
  }

  std::span<const std::byte> bytes_;
  const std::string& label_;
  size_t pos_ = 0;
  size_t opcode_offset_ = 0;
  DecodeBudget budget_;  // the pickle's, for everything its content makes us allocate
  uint64_t max_depth_;
  std::vector<Node> nodes_;
  std::vector<Ref> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, Ref> memo_;
};

}  // namespace

PyValue unpickle(std::span<const std::byte> bytes, const std::string& label) {
  return Unpickler(bytes, label, bytes.size()).run();
}

PyValue decode_object_npy(std::span<const std::byte> bytes, const std::string& label) {
  const NpyHeader header = parse_npy_header(bytes, label);
  check(header.is_object, label, ": dtype ", header.descr, " is not an object array; read it with numpy::read_npy");
  return Unpickler(bytes.subspan(header.data_offset), label, bytes.size()).run();
}

PyValue read_object_npy(const std::filesystem::path& path) {
  const MappedFile file(path);
  return decode_object_npy(file.bytes(), path.string());
}

}  // namespace fibertune::numpy
