#include "serve/msgpack_numpy.h"

#define MSGPACK_NO_BOOST 1
#include <msgpack.hpp>

#include <cstring>
#include <limits>
#include <sstream>

#include "core/error.h"
#include "core/shape_text.h"

namespace fibertune::serve {
namespace {

constexpr size_t kMaxDepth = 32;
// Entries of one map or list: far above any observation, far below what would let a small
// frame make the decoder allocate a lot (each msgpack object is 24 bytes).
constexpr size_t kMaxEntries = size_t{1} << 20;

struct Dtype {
  char kind = 0;  // b, i, u, f
  int64_t size = 0;
};

Dtype parse_dtype(std::string_view dtype, std::string_view what) {
  const auto refuse = [&](const char* why) -> Dtype {
    fail("serve: '", what, "': dtype '", dtype, "' ", why,
         " (expected a numeric numpy dtype: |b1, |u1, |i1, <i2, <i4, <i8, <u2, <u4, <u8, <f4, <f8)");
  };
  if (dtype.size() < 3) return refuse("is not a numpy dtype string");
  const char order = dtype[0];
  const char kind = dtype[1];
  int64_t size = 0;
  for (char c : dtype.substr(2)) {
    if (c < '0' || c > '9' || size > 16) return refuse("is not a numpy dtype string");
    size = size * 10 + (c - '0');
  }
  if (order != '<' && order != '|' && order != '=' && !(order == '>' && size == 1)) return refuse("is big-endian");
  const bool ok = (kind == 'b' && size == 1) ||
                  ((kind == 'i' || kind == 'u') && (size == 1 || size == 2 || size == 4 || size == 8)) ||
                  (kind == 'f' && (size == 4 || size == 8));
  if (!ok) return refuse("carries no numbers this server reads");
  return {kind, size};
}

template <typename T>
void append_as_floats(const std::string& data, std::vector<float>& out) {
  const size_t n = data.size() / sizeof(T);
  out.resize(n);
  for (size_t i = 0; i < n; ++i) {
    T v;
    std::memcpy(&v, data.data() + i * sizeof(T), sizeof(T));
    out[i] = static_cast<float>(v);
  }
}

std::string key_text(const msgpack::object& k, const std::string& path) {
  if (k.type == msgpack::type::STR) return {k.via.str.ptr, k.via.str.size};
  if (k.type == msgpack::type::BIN) return {k.via.bin.ptr, k.via.bin.size};
  fail("serve: a key in '", path.empty() ? "(the message)" : path, "' is not text (msgpack type ",
       static_cast<int>(k.type), ")");
}

// The entry `name` of a msgpack map (str or bin key), or nullptr.
const msgpack::object* find(const msgpack::object& map, std::string_view name) {
  for (uint32_t i = 0; i < map.via.map.size; ++i) {
    const auto& k = map.via.map.ptr[i].key;
    if ((k.type == msgpack::type::STR && std::string_view(k.via.str.ptr, k.via.str.size) == name) ||
        (k.type == msgpack::type::BIN && std::string_view(k.via.bin.ptr, k.via.bin.size) == name))
      return &map.via.map.ptr[i].val;
  }
  return nullptr;
}

std::string text_of(const msgpack::object& o, const std::string& path, std::string_view field) {
  if (o.type == msgpack::type::STR) return {o.via.str.ptr, o.via.str.size};
  if (o.type == msgpack::type::BIN) return {o.via.bin.ptr, o.via.bin.size};
  fail("serve: '", path, "': the array's '", field, "' is not text");
}

NdArray ndarray_of(const msgpack::object& map, const std::string& path) {
  const auto* data = find(map, "data");
  const auto* dtype = find(map, "dtype");
  const auto* shape = find(map, "shape");
  check(data && dtype && shape, "serve: '", path, "': an __ndarray__ map needs 'data', 'dtype' and 'shape'");
  NdArray a;
  a.dtype = text_of(*dtype, path, "dtype");
  a.data = text_of(*data, path, "data");
  check(shape->type == msgpack::type::ARRAY && shape->via.array.size <= 32, "serve: '", path,
        "': the array's 'shape' is not a list of at most 32 sizes");
  int64_t elements = 1;
  for (uint32_t i = 0; i < shape->via.array.size; ++i) {
    const auto& d = shape->via.array.ptr[i];
    check(d.type == msgpack::type::POSITIVE_INTEGER && d.via.u64 <= (uint64_t{1} << 40), "serve: '", path,
          "': the array's 'shape' holds a value that is not a size");
    a.shape.push_back(static_cast<int64_t>(d.via.u64));
    elements *= a.shape.back();
    check(elements <= (int64_t{1} << 40), "serve: '", path, "': shape ", shape_text(a.shape), " is too large");
  }
  const int64_t item = dtype_item_size(a.dtype, path);
  check(static_cast<int64_t>(a.data.size()) == elements * item, "serve: '", path, "': data has ", a.data.size(),
        " bytes, shape ", shape_text(a.shape), " of ", a.dtype, " needs ", elements * item);
  return a;
}

Value scalar_of(const msgpack::object& o, const std::string& path) {
  switch (o.type) {
    case msgpack::type::NIL: return std::monostate{};
    case msgpack::type::BOOLEAN: return o.via.boolean;
    case msgpack::type::POSITIVE_INTEGER:
      check(o.via.u64 <= static_cast<uint64_t>(std::numeric_limits<int64_t>::max()), "serve: '", path,
            "': integer out of range");
      return static_cast<int64_t>(o.via.u64);
    case msgpack::type::NEGATIVE_INTEGER: return o.via.i64;
    case msgpack::type::FLOAT32:
    case msgpack::type::FLOAT64: return o.via.f64;
    case msgpack::type::STR: return std::string(o.via.str.ptr, o.via.str.size);
    case msgpack::type::BIN: return std::string(o.via.bin.ptr, o.via.bin.size);
    default: fail("serve: '", path, "' has a value of msgpack type ", static_cast<int>(o.type), " (unsupported)");
  }
}

// A list of numbers as a 1-D float64 array.
NdArray list_of(const msgpack::object& o, const std::string& path) {
  NdArray a{"<f8", {static_cast<int64_t>(o.via.array.size)}, {}};
  a.data.resize(o.via.array.size * sizeof(double));
  for (uint32_t i = 0; i < o.via.array.size; ++i) {
    const Value v = scalar_of(o.via.array.ptr[i], path);
    double x = 0;
    if (const auto* n = std::get_if<int64_t>(&v))
      x = static_cast<double>(*n);
    else if (const auto* f = std::get_if<double>(&v))
      x = *f;
    else if (const auto* b = std::get_if<bool>(&v))
      x = *b ? 1 : 0;
    else
      fail("serve: '", path, "' is a list of something other than numbers");
    std::memcpy(a.data.data() + i * sizeof(double), &x, sizeof(double));
  }
  return a;
}

void flatten(const msgpack::object& map, const std::string& prefix, Message& out) {
  for (uint32_t i = 0; i < map.via.map.size; ++i) {
    const auto& kv = map.via.map.ptr[i];
    const std::string path = prefix.empty() ? key_text(kv.key, prefix) : prefix + "/" + key_text(kv.key, prefix);
    const auto& v = kv.val;
    if (v.type == msgpack::type::MAP && find(v, "__ndarray__")) {
      out[path] = ndarray_of(v, path);
    } else if (v.type == msgpack::type::MAP && find(v, "__npgeneric__")) {
      const auto* data = find(v, "data");
      check(data != nullptr, "serve: '", path, "': an __npgeneric__ map needs 'data'");
      out[path] = scalar_of(*data, path);
    } else if (v.type == msgpack::type::MAP) {
      flatten(v, path, out);
    } else if (v.type == msgpack::type::ARRAY) {
      out[path] = list_of(v, path);
    } else {
      out[path] = scalar_of(v, path);
    }
  }
}

// msgpack-cxx writes through any type with write(const char*, size_t).
struct StringSink {
  std::string* s;
  void write(const char* p, size_t n) { s->append(p, n); }
};

}  // namespace

int64_t NdArray::elements() const {
  int64_t n = 1;
  for (auto d : shape) n *= d;
  return n;
}

int64_t dtype_item_size(std::string_view dtype, std::string_view what) { return parse_dtype(dtype, what).size; }

Message decode_message(std::string_view frame) {
  msgpack::object_handle handle;
  size_t offset = 0;
  try {
    const msgpack::unpack_limit limit(kMaxEntries, kMaxEntries, frame.size(), frame.size(), 0, kMaxDepth);
    handle = msgpack::unpack(frame.data(), frame.size(), offset, nullptr, nullptr, limit);
  } catch (const std::exception& e) {
    fail("serve: the frame is not valid msgpack (", e.what(), ")");
  }
  check(offset == frame.size(), "serve: the frame holds ", frame.size() - offset, " bytes after its message");
  const auto& root = handle.get();
  check(root.type == msgpack::type::MAP, "serve: the frame is not a msgpack map (msgpack type ",
        static_cast<int>(root.type), ")");
  Message m;
  flatten(root, "", m);
  return m;
}

std::vector<float> to_floats(const NdArray& a, std::string_view what) {
  const Dtype d = parse_dtype(a.dtype, what);
  std::vector<float> out;
  if (d.kind == 'f' && d.size == 4)
    append_as_floats<float>(a.data, out);
  else if (d.kind == 'f')
    append_as_floats<double>(a.data, out);
  else if (d.kind == 'b' || (d.kind == 'u' && d.size == 1))
    append_as_floats<uint8_t>(a.data, out);
  else if (d.kind == 'u' && d.size == 2)
    append_as_floats<uint16_t>(a.data, out);
  else if (d.kind == 'u' && d.size == 4)
    append_as_floats<uint32_t>(a.data, out);
  else if (d.kind == 'u')
    append_as_floats<uint64_t>(a.data, out);
  else if (d.size == 1)
    append_as_floats<int8_t>(a.data, out);
  else if (d.size == 2)
    append_as_floats<int16_t>(a.data, out);
  else if (d.size == 4)
    append_as_floats<int32_t>(a.data, out);
  else
    append_as_floats<int64_t>(a.data, out);
  return out;
}

Packer& Packer::map(uint32_t entries) {
  StringSink sink{&out_};
  msgpack::packer<StringSink>(sink).pack_map(entries);
  return *this;
}
Packer& Packer::key(std::string_view k) { return text(k); }
Packer& Packer::text(std::string_view v) {
  StringSink sink{&out_};
  msgpack::packer<StringSink> p(sink);
  p.pack_str(static_cast<uint32_t>(v.size()));
  p.pack_str_body(v.data(), static_cast<uint32_t>(v.size()));
  return *this;
}
Packer& Packer::real(double v) {
  StringSink sink{&out_};
  msgpack::packer<StringSink>(sink).pack_double(v);
  return *this;
}
Packer& Packer::integer(int64_t v) {
  StringSink sink{&out_};
  msgpack::packer<StringSink>(sink).pack_int64(v);
  return *this;
}
Packer& Packer::boolean(bool v) {
  StringSink sink{&out_};
  msgpack::packer<StringSink> p(sink);
  v ? p.pack_true() : p.pack_false();
  return *this;
}
Packer& Packer::nil() {
  StringSink sink{&out_};
  msgpack::packer<StringSink>(sink).pack_nil();
  return *this;
}

Packer& Packer::array(const NdArray& a) {
  StringSink sink{&out_};
  msgpack::packer<StringSink> p(sink);
  const auto bin = [&](std::string_view b) {
    p.pack_bin(static_cast<uint32_t>(b.size()));
    p.pack_bin_body(b.data(), static_cast<uint32_t>(b.size()));
  };
  p.pack_map(4);
  bin("__ndarray__");
  p.pack_true();
  bin("data");
  bin(a.data);
  bin("dtype");
  text(a.dtype);
  bin("shape");
  p.pack_array(static_cast<uint32_t>(a.shape.size()));
  for (auto d : a.shape) p.pack_int64(d);
  return *this;
}

Packer& Packer::value(const Value& v) {
  std::visit(
      [this](const auto& x) {
        using T = std::decay_t<decltype(x)>;
        if constexpr (std::is_same_v<T, std::monostate>)
          nil();
        else if constexpr (std::is_same_v<T, bool>)
          boolean(x);
        else if constexpr (std::is_same_v<T, int64_t>)
          integer(x);
        else if constexpr (std::is_same_v<T, double>)
          real(x);
        else if constexpr (std::is_same_v<T, std::string>)
          text(x);
        else
          array(x);
      },
      v);
  return *this;
}

std::string encode_message(const Message& m) {
  Packer p;
  p.map(static_cast<uint32_t>(m.size()));
  for (const auto& [k, v] : m) p.key(k).value(v);
  return p.take();
}

NdArray float32_array(const std::vector<int64_t>& shape, const float* values) {
  NdArray a{"<f4", shape, {}};
  a.data.assign(reinterpret_cast<const char*>(values), static_cast<size_t>(a.elements()) * sizeof(float));
  return a;
}

}  // namespace fibertune::serve
