// openpi's wire format: msgpack maps whose numpy arrays are maps of their own.
// ref: openpi packages/openpi-client/src/openpi_client/msgpack_numpy.py (pack_array, unpack_array)
//
//   np.ndarray -> {b"__ndarray__": True, b"data": arr.tobytes(), b"dtype": arr.dtype.str, b"shape": arr.shape}
//   np.generic -> {b"__npgeneric__": True, b"data": x.item(), b"dtype": x.dtype.str}
//
// Python packs `bytes` as msgpack bin (use_bin_type=True), so those five keys travel as *bin*,
// not str, and openpi's object_hook matches them only as bin; every other key ("actions",
// "observation/image") is str. The decoder accepts either for the marker keys; the encoder
// writes bin, as Python does.
//
// A decoded message is flattened: nested maps' keys are joined with '/', so ALOHA-style
// {"images": {"cam_high": ...}} and LIBERO-style {"observation/image": ...} are both addressed
// by path. Lists of numbers become 1-D "<f8" arrays; other lists are refused.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace fibertune::serve {

// A numpy array as it travels: numpy's dtype string ("|u1", "<f4"), the C-order shape, and the
// raw element bytes.
struct NdArray {
  std::string dtype;
  std::vector<int64_t> shape;
  std::string data;

  int64_t elements() const;
  bool operator==(const NdArray&) const = default;
};

// The leaves a client sends: nil, bool, integer, float, text, array.
using Value = std::variant<std::monostate, bool, int64_t, double, std::string, NdArray>;
// One message, flattened by path.
using Message = std::map<std::string, Value>;

// The bytes of one element of `dtype`, for the dtypes numpy sends that carry numbers
// (b1, i1..i8, u1..u8, f2..f8; little-endian or byte-order-free). Throws fibertune::Error
// naming `what` for others (complex, big-endian, strings, objects).
int64_t dtype_item_size(std::string_view dtype, std::string_view what);

// Decodes one frame. Throws fibertune::Error ("serve: ...") on bytes that are not one msgpack
// map, nesting deeper than 32, an array map whose data size is not shape x dtype, keys that
// are not text, or values of another kind.
Message decode_message(std::string_view frame);

// The array's elements as float / double in C order. Throws fibertune::Error naming `what`
// when the dtype carries no numbers.
std::vector<float> to_floats(const NdArray& a, std::string_view what);

// A msgpack-numpy writer: maps, str keys and the leaves above, in the order written.
//   Packer p; p.map(2).key("actions").array(a).key("policy_timing").map(1).key("infer_ms").real(1.5);
class Packer {
 public:
  Packer& map(uint32_t entries);
  Packer& key(std::string_view k);
  Packer& text(std::string_view v);
  Packer& real(double v);
  Packer& integer(int64_t v);
  Packer& boolean(bool v);
  Packer& nil();
  Packer& array(const NdArray& a);
  Packer& value(const Value& v);
  // The bytes written so far.
  const std::string& bytes() const { return out_; }
  std::string take() { return std::move(out_); }

 private:
  std::string out_;
};

// A flat message packed as one map (str keys; arrays as msgpack-numpy maps).
std::string encode_message(const Message& m);

// An NdArray of float32 ("<f4") with `shape` from `values` (which must hold prod(shape)).
NdArray float32_array(const std::vector<int64_t>& shape, const float* values);

}  // namespace fibertune::serve
