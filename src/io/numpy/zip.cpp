#include "io/numpy/zip.h"

#include <algorithm>

#include <fmt/format.h>

#include "core/error.h"
#include "io/numpy/deflate.h"

namespace fibertune::numpy {

namespace {

// ref: APPNOTE 4.3 — record signatures and fixed record sizes.
constexpr uint32_t kLocalHeaderSignature = 0x04034b50;
constexpr uint32_t kCentralHeaderSignature = 0x02014b50;
constexpr uint32_t kEndSignature = 0x06054b50;
constexpr uint32_t kZip64EndSignature = 0x06064b50;
constexpr uint32_t kZip64LocatorSignature = 0x07064b50;
constexpr size_t kLocalHeaderSize = 30;
constexpr size_t kCentralHeaderSize = 46;
constexpr size_t kEndSize = 22;
constexpr size_t kZip64EndSize = 56;
constexpr size_t kZip64LocatorSize = 20;
constexpr size_t kMaxCommentSize = 0xffff;
// ref: APPNOTE 4.5.3 — the ZIP64 extra field's id; a 32-bit field holding 0xFFFFFFFF (16-bit:
// 0xFFFF) means "the value is in the ZIP64 record".
constexpr uint16_t kZip64ExtraId = 0x0001;
constexpr uint32_t kMax32 = 0xffffffff;
constexpr uint16_t kMax16 = 0xffff;
constexpr uint16_t kStored = 0;
constexpr uint16_t kDeflated = 8;
constexpr uint16_t kFlagEncrypted = 1 << 0;

// Little-endian field access with bounds checked against the whole archive.
class Cursor {
 public:
  Cursor(std::span<const std::byte> bytes, uint64_t pos, const std::string& context)
      : bytes_(bytes), pos_(pos), context_(context) {}

  uint64_t pos() const { return pos_; }
  void skip(uint64_t n) {
    need(n);
    pos_ += n;
  }
  uint16_t u16() { return static_cast<uint16_t>(take(2)); }
  uint32_t u32() { return static_cast<uint32_t>(take(4)); }
  uint64_t u64() { return take(8); }
  std::string_view text(size_t n) {
    need(n);
    const std::string_view out(reinterpret_cast<const char*>(bytes_.data()) + pos_, n);
    pos_ += n;
    return out;
  }

 private:
  void need(uint64_t n) const {
    check(pos_ <= bytes_.size() && n <= bytes_.size() - pos_, context_, ": record runs past the end of the archive");
  }
  uint64_t take(size_t width) {
    need(width);
    uint64_t value = 0;
    for (size_t i = 0; i < width; ++i) value |= static_cast<uint64_t>(bytes_[pos_ + i]) << (8 * i);
    pos_ += width;
    return value;
  }

  std::span<const std::byte> bytes_;
  uint64_t pos_;
  const std::string& context_;
};

struct Directory {
  uint64_t count = 0;
  uint64_t size = 0;
  uint64_t offset = 0;
};

// ref: APPNOTE 4.3.16 — the end record is the last 22 bytes plus a comment of up to 64 KiB,
// so it is found by scanning backwards for its signature.
uint64_t find_end_record(std::span<const std::byte> bytes, const std::string& label) {
  check(bytes.size() >= kEndSize, label, ": not a zip archive (", bytes.size(), " bytes)");
  const uint64_t last = bytes.size() - kEndSize;
  const uint64_t first = last > kMaxCommentSize ? last - kMaxCommentSize : 0;
  for (uint64_t pos = last + 1; pos-- > first;) {
    Cursor cursor(bytes, pos, label);
    if (cursor.u32() != kEndSignature) continue;
    cursor.skip(16);
    if (pos + kEndSize + cursor.u16() == bytes.size()) return pos;
  }
  fail(label, ": not a zip archive (no end of central directory record)");
}

Directory read_directory(std::span<const std::byte> bytes, const std::string& label) {
  const uint64_t end = find_end_record(bytes, label);
  Cursor cursor(bytes, end + 4, label);
  const uint16_t disk = cursor.u16();
  const uint16_t directory_disk = cursor.u16();
  const uint16_t disk_count = cursor.u16();
  Directory directory;
  directory.count = cursor.u16();
  directory.size = cursor.u32();
  directory.offset = cursor.u32();
  check(disk == 0 && directory_disk == 0 && disk_count == directory.count, label,
        ": multi-disk zip archives are not supported");
  bool have_zip64 = false;
  // ref: APPNOTE 4.3.15 — a ZIP64 locator, when present, sits just before the end record.
  if (end >= kZip64LocatorSize) {
    Cursor locator(bytes, end - kZip64LocatorSize, label);
    if (locator.u32() == kZip64LocatorSignature) {
      locator.skip(4);
      const uint64_t record = locator.u64();
      check(record <= end - kZip64LocatorSize && end - kZip64LocatorSize - record >= kZip64EndSize, label,
            ": ZIP64 end record out of bounds");
      Cursor zip64(bytes, record, label);
      check(zip64.u32() == kZip64EndSignature, label, ": bad ZIP64 end record signature");
      zip64.skip(8 + 2 + 2 + 4 + 4 + 8);  // size, versions, disk numbers, count on this disk
      directory.count = zip64.u64();
      directory.size = zip64.u64();
      directory.offset = zip64.u64();
      have_zip64 = true;
    }
  }
  check(have_zip64 || (directory.count != kMax16 && directory.size != kMax32 && directory.offset != kMax32), label,
        ": ZIP64 archive without a ZIP64 end record");
  check(directory.offset <= end && directory.size <= end - directory.offset, label, ": central directory (offset ",
        directory.offset, ", ", directory.size, " bytes) is out of bounds");
  // Each entry takes at least kCentralHeaderSize bytes, which bounds what `count` may claim.
  check(directory.count <= directory.size / kCentralHeaderSize, label, ": central directory of ", directory.size,
        " bytes cannot hold ", directory.count, " entries");
  return directory;
}

// ref: APPNOTE 4.5.3 — the ZIP64 extra field lists, in this order, only the values whose
// 32-bit fields hold 0xFFFFFFFF.
void apply_zip64_extra(std::string_view extra, ZipEntry& entry, bool usize_in_extra, bool csize_in_extra,
                       bool offset_in_extra, const std::string& context) {
  const std::span<const std::byte> bytes(reinterpret_cast<const std::byte*>(extra.data()), extra.size());
  Cursor cursor(bytes, 0, context);
  while (cursor.pos() + 4 <= extra.size()) {
    const uint16_t id = cursor.u16();
    const uint16_t size = cursor.u16();
    if (id != kZip64ExtraId) {
      cursor.skip(size);
      continue;
    }
    Cursor field(bytes.subspan(0, std::min<size_t>(extra.size(), cursor.pos() + size)), cursor.pos(), context);
    if (usize_in_extra) entry.uncompressed_size = field.u64();
    if (csize_in_extra) entry.compressed_size = field.u64();
    if (offset_in_extra) entry.local_header_offset = field.u64();
    return;
  }
  check(!usize_in_extra && !csize_in_extra && !offset_in_extra, context,
        ": sizes marked as ZIP64 but no ZIP64 extra field");
}

}  // namespace

ZipReader::ZipReader(std::span<const std::byte> bytes, std::string label)
    : bytes_(bytes), label_(std::move(label)), budget_(label_, bytes.size()) {
  const Directory directory = read_directory(bytes_, label_);
  Cursor cursor(bytes_.subspan(0, directory.offset + directory.size), directory.offset, label_);
  entries_.reserve(directory.count);
  for (uint64_t i = 0; i < directory.count; ++i) {
    check(cursor.u32() == kCentralHeaderSignature, label_, ": bad central directory entry ", i);
    cursor.skip(2 + 2);  // version made by, version needed
    const uint16_t flags = cursor.u16();
    ZipEntry entry;
    entry.method = cursor.u16();
    cursor.skip(2 + 2);  // time, date
    entry.crc32 = cursor.u32();
    entry.compressed_size = cursor.u32();
    entry.uncompressed_size = cursor.u32();
    const uint16_t name_size = cursor.u16();
    const uint16_t extra_size = cursor.u16();
    const uint16_t comment_size = cursor.u16();
    cursor.skip(2 + 2 + 4);  // disk start, internal and external attributes
    entry.local_header_offset = cursor.u32();
    entry.name = std::string(cursor.text(name_size));
    const std::string context = label_ + ": member '" + entry.name + "'";
    apply_zip64_extra(cursor.text(extra_size), entry, entry.uncompressed_size == kMax32,
                      entry.compressed_size == kMax32, entry.local_header_offset == kMax32, context);
    cursor.skip(comment_size);
    check((flags & kFlagEncrypted) == 0, context, ": encrypted members are not supported");
    check(index_.emplace(entry.name, entries_.size()).second, context, ": appears twice in the archive");
    entries_.push_back(std::move(entry));
  }
  charged_.assign(entries_.size(), false);
}

const ZipEntry* ZipReader::find(std::string_view name) const {
  const auto found = index_.find(name);
  return found == index_.end() ? nullptr : &entries_[found->second];
}

void ZipReader::charge(const ZipEntry& entry) const {
  const auto found = index_.find(entry.name);
  // An entry that is not one of ours (a caller's copy) cannot be tracked, so it pays each time.
  const bool ours = found != index_.end() && &entries_[found->second] == &entry;
  if (ours && charged_[found->second]) return;
  budget_.take(entry.uncompressed_size, "member '" + entry.name + "'");
  if (ours) charged_[found->second] = true;
}

std::vector<std::byte> ZipReader::read(const ZipEntry& entry) const {
  const std::string context = label_ + ": member '" + entry.name + "'";
  Cursor cursor(bytes_, entry.local_header_offset, context);
  check(cursor.u32() == kLocalHeaderSignature, context, ": bad local header at offset ", entry.local_header_offset);
  cursor.skip(kLocalHeaderSize - 4 - 4);
  const uint16_t name_size = cursor.u16();
  const uint16_t extra_size = cursor.u16();
  check(cursor.text(name_size) == entry.name, context, ": local header names a different member");
  cursor.skip(extra_size);
  const uint64_t start = cursor.pos();
  check(entry.compressed_size <= bytes_.size() - start, context, ": data (", entry.compressed_size, " bytes at offset ",
        start, ") runs past the end of the archive");
  const auto data = bytes_.subspan(start, entry.compressed_size);
  check(entry.method == kStored || entry.method == kDeflated, context, ": unsupported compression method ",
        entry.method, " (supported: 0 stored, 8 deflated)");
  check(entry.method != kStored || entry.compressed_size == entry.uncompressed_size, context,
        ": stored member's sizes differ (", entry.compressed_size, " vs ", entry.uncompressed_size, ")");
  charge(entry);
  std::vector<std::byte> out = entry.method == kStored ? std::vector<std::byte>(data.begin(), data.end())
                                                       : inflate_raw(data, entry.uncompressed_size, context);
  const uint32_t actual = crc32(out);
  check(actual == entry.crc32, context,
        fmt::format(": CRC-32 mismatch (stored {:x}, computed {:x})", entry.crc32, actual));
  return out;
}

}  // namespace fibertune::numpy
