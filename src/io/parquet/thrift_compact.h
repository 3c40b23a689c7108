// Thrift compact protocol, the serialisation of every Parquet metadata structure (file footer,
// page headers). Only what Parquet uses: structs, lists, binary/string, integers, booleans,
// doubles; sets and maps are skipped when they appear in fields we do not know.
// ref: thrift doc/specs/thrift-compact-protocol.md
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace fibertune::parquet::thrift {

// Compact type ids, as they appear in field and list headers.
enum Type : uint8_t {
  kStop = 0,
  kTrue = 1,  // a boolean field whose value is true; in lists, any boolean element
  kFalse = 2,
  kByte = 3,
  kI16 = 4,
  kI32 = 5,
  kI64 = 6,
  kDouble = 7,
  kBinary = 8,
  kList = 9,
  kSet = 10,
  kMap = 11,
  kStruct = 12,
};

struct FieldHeader {
  int16_t id = 0;
  uint8_t type = kStop;
};

struct ListHeader {
  uint8_t element_type = kStop;
  uint32_t size = 0;
};

// Reads compact-protocol values from a bounded buffer. Every read checks the bounds; a read past
// the end, a malformed varint, a nesting deeper than kMaxDepth, a field of an unexpected type or
// a list longer than the bytes left throws fibertune::Error with a message that says what was
// wrong (callers prefix the file and the structure being read).
class Decoder {
 public:
  static constexpr int kMaxDepth = 64;

  explicit Decoder(std::span<const uint8_t> bytes) : bytes_(bytes) {}

  // Enter/leave a struct: field ids are delta-coded relative to the previous field of the same
  // struct, so each struct level keeps its own last id.
  void begin_struct();
  void end_struct();
  // The next field of the current struct; type kStop when the struct ends.
  FieldHeader next_field();

  // Typed reads of a field's value; each checks that the header carries the expected type.
  bool read_bool(const FieldHeader& field);
  int8_t read_byte(const FieldHeader& field);
  int32_t read_i32(const FieldHeader& field);
  int64_t read_i64(const FieldHeader& field);
  std::string read_binary(const FieldHeader& field);
  // A list field's header; checks that the elements have type `element_type`.
  ListHeader read_list(const FieldHeader& field, uint8_t element_type);

  // Element reads inside a list.
  int32_t read_i32_element() { return static_cast<int32_t>(zigzag(varint())); }
  std::string read_binary_element();

  // Skips a value of any type, including nested structs, lists, sets and maps.
  void skip(uint8_t type);

  size_t position() const { return pos_; }

 private:
  uint8_t byte();
  uint64_t varint();
  static int64_t zigzag(uint64_t v) { return static_cast<int64_t>(v >> 1) ^ -static_cast<int64_t>(v & 1); }
  void expect(const FieldHeader& field, uint8_t type) const;
  void skip_bytes(uint64_t count);
  void enter();

  std::span<const uint8_t> bytes_;
  size_t pos_ = 0;
  std::vector<int16_t> last_ids_;
  int depth_ = 0;
};

// Writes compact-protocol values into a growing byte string.
class Encoder {
 public:
  void begin_struct();
  // Writes the STOP byte that closes the current struct.
  void end_struct();

  void field_bool(int16_t id, bool value);
  void field_i32(int16_t id, int32_t value);
  void field_i64(int16_t id, int64_t value);
  void field_binary(int16_t id, std::string_view value);
  // A struct-valued field: writes the header and enters the struct; close with end_struct().
  void field_struct(int16_t id);
  // A list-valued field header; the caller then writes `size` elements.
  void field_list(int16_t id, uint8_t element_type, uint32_t size);

  void element_i32(int32_t value) { varint(zigzag(value)); }
  void element_binary(std::string_view value);

  const std::string& bytes() const { return out_; }

 private:
  void field_header(int16_t id, uint8_t type);
  void varint(uint64_t value);
  static uint64_t zigzag(int64_t v) { return (static_cast<uint64_t>(v) << 1) ^ static_cast<uint64_t>(v >> 63); }

  std::string out_;
  std::vector<int16_t> last_ids_;
};

}  // namespace fibertune::parquet::thrift
