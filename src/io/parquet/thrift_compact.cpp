#include "io/parquet/thrift_compact.h"

#include <cstring>

#include "core/error.h"

namespace fibertune::parquet::thrift {

void Decoder::enter() { check(++depth_ <= kMaxDepth, "thrift: nesting deeper than ", kMaxDepth, " at byte ", pos_); }

void Decoder::begin_struct() {
  enter();
  last_ids_.push_back(0);
}

void Decoder::end_struct() {
  last_ids_.pop_back();
  --depth_;
}

uint8_t Decoder::byte() {
  check(pos_ < bytes_.size(), "thrift: truncated at byte ", pos_);
  return bytes_[pos_++];
}

uint64_t Decoder::varint() {
  uint64_t value = 0;
  for (int shift = 0; shift < 64; shift += 7) {
    const uint8_t b = byte();
    value |= static_cast<uint64_t>(b & 0x7f) << shift;
    if ((b & 0x80) == 0) return value;
  }
  fail("thrift: varint longer than 10 bytes at byte ", pos_);
}

void Decoder::skip_bytes(uint64_t count) {
  check(count <= bytes_.size() - pos_, "thrift: ", count, "-byte value at byte ", pos_, " runs past the end (",
        bytes_.size(), " bytes)");
  pos_ += count;
}

FieldHeader Decoder::next_field() {
  const uint8_t header = byte();
  FieldHeader field;
  field.type = header & 0x0f;
  if (field.type == kStop) return field;
  // ref: compact protocol, "Struct encoding": a 4-bit delta, or 0 followed by a zigzag i16.
  const int delta = header >> 4;
  const int64_t id = delta != 0 ? last_ids_.back() + delta : zigzag(varint());
  check(id >= -32768 && id <= 32767, "thrift: field id ", id, " out of range at byte ", pos_);
  field.id = static_cast<int16_t>(id);
  last_ids_.back() = field.id;
  return field;
}

void Decoder::expect(const FieldHeader& field, uint8_t type) const {
  const bool is_bool = type == kTrue || type == kFalse;
  const bool ok = is_bool ? (field.type == kTrue || field.type == kFalse) : field.type == type;
  check(ok, "thrift: field ", field.id, " has compact type ", int{field.type}, ", expected ", int{type},
        " (before byte ", pos_, ")");
}

bool Decoder::read_bool(const FieldHeader& field) {
  expect(field, kTrue);
  return field.type == kTrue;
}

int8_t Decoder::read_byte(const FieldHeader& field) {
  expect(field, kByte);
  return static_cast<int8_t>(byte());
}

int32_t Decoder::read_i32(const FieldHeader& field) {
  expect(field, kI32);
  const int64_t value = zigzag(varint());
  check(value >= INT32_MIN && value <= INT32_MAX, "thrift: field ", field.id, " value ", value, " does not fit i32");
  return static_cast<int32_t>(value);
}

int64_t Decoder::read_i64(const FieldHeader& field) {
  expect(field, kI64);
  return zigzag(varint());
}

std::string Decoder::read_binary_element() {
  const uint64_t size = varint();
  const size_t start = pos_;
  skip_bytes(size);
  return {reinterpret_cast<const char*>(bytes_.data() + start), static_cast<size_t>(size)};
}

std::string Decoder::read_binary(const FieldHeader& field) {
  expect(field, kBinary);
  return read_binary_element();
}

ListHeader Decoder::read_list(const FieldHeader& field, uint8_t element_type) {
  expect(field, kList);
  const uint8_t header = byte();
  ListHeader list;
  list.element_type = header & 0x0f;
  // ref: compact protocol, "List and Set": sizes up to 14 in the high nibble, else a varint.
  uint64_t size = header >> 4;
  if (size == 15) size = varint();
  // Every element takes at least one byte, so a longer list cannot be in the buffer.
  check(size <= bytes_.size() - pos_, "thrift: list of ", size, " elements at byte ", pos_, " is longer than the ",
        bytes_.size() - pos_, " bytes left");
  list.size = static_cast<uint32_t>(size);
  const bool bool_ok = element_type == kTrue && (list.element_type == kTrue || list.element_type == kFalse);
  check(size == 0 || bool_ok || list.element_type == element_type, "thrift: list field ", field.id,
        " has elements of compact type ", int{list.element_type}, ", expected ", int{element_type});
  return list;
}

void Decoder::skip(uint8_t type) {
  switch (type) {
    case kTrue:
    case kFalse: return;  // the value is in the field header
    case kByte: byte(); return;
    case kI16:
    case kI32:
    case kI64: varint(); return;
    case kDouble: skip_bytes(8); return;
    case kBinary: skip_bytes(varint()); return;
    case kStruct: {
      begin_struct();
      for (FieldHeader f = next_field(); f.type != kStop; f = next_field()) skip(f.type);
      end_struct();
      return;
    }
    case kList:
    case kSet: {
      enter();
      const uint8_t header = byte();
      uint64_t size = header >> 4;
      if (size == 15) size = varint();
      check(size <= bytes_.size() - pos_, "thrift: list of ", size, " elements at byte ", pos_, " runs past the end");
      const uint8_t element = header & 0x0f;
      for (uint64_t i = 0; i < size; ++i) {
        // Boolean list elements are one byte each, unlike boolean fields.
        if (element == kTrue || element == kFalse)
          byte();
        else
          skip(element);
      }
      --depth_;
      return;
    }
    case kMap: {
      enter();
      const uint64_t size = varint();
      if (size != 0) {
        check(size <= bytes_.size() - pos_, "thrift: map of ", size, " entries at byte ", pos_, " runs past the end");
        const uint8_t kinds = byte();
        for (uint64_t i = 0; i < size; ++i) {
          for (const uint8_t element : {static_cast<uint8_t>(kinds >> 4), static_cast<uint8_t>(kinds & 0x0f)}) {
            if (element == kTrue || element == kFalse)
              byte();
            else
              skip(element);
          }
        }
      }
      --depth_;
      return;
    }
    default: fail("thrift: unknown compact type ", int{type}, " at byte ", pos_);
  }
}

void Encoder::begin_struct() { last_ids_.push_back(0); }

void Encoder::end_struct() {
  out_.push_back(static_cast<char>(kStop));
  last_ids_.pop_back();
}

void Encoder::varint(uint64_t value) {
  while (value >= 0x80) {
    out_.push_back(static_cast<char>((value & 0x7f) | 0x80));
    value >>= 7;
  }
  out_.push_back(static_cast<char>(value));
}

void Encoder::field_header(int16_t id, uint8_t type) {
  const int delta = id - last_ids_.back();
  if (delta > 0 && delta <= 15) {
    out_.push_back(static_cast<char>((delta << 4) | type));
  } else {
    out_.push_back(static_cast<char>(type));
    varint(zigzag(id));
  }
  last_ids_.back() = id;
}

void Encoder::field_bool(int16_t id, bool value) { field_header(id, value ? kTrue : kFalse); }

void Encoder::field_i32(int16_t id, int32_t value) {
  field_header(id, kI32);
  varint(zigzag(value));
}

void Encoder::field_i64(int16_t id, int64_t value) {
  field_header(id, kI64);
  varint(zigzag(value));
}

void Encoder::element_binary(std::string_view value) {
  varint(value.size());
  out_.append(value);
}

void Encoder::field_binary(int16_t id, std::string_view value) {
  field_header(id, kBinary);
  element_binary(value);
}

void Encoder::field_struct(int16_t id) {
  field_header(id, kStruct);
  begin_struct();
}

void Encoder::field_list(int16_t id, uint8_t element_type, uint32_t size) {
  field_header(id, kList);
  if (size < 15) {
    out_.push_back(static_cast<char>((size << 4) | element_type));
  } else {
    out_.push_back(static_cast<char>(0xf0 | element_type));
    varint(size);
  }
}

}  // namespace fibertune::parquet::thrift
