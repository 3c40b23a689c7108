// Reading ZIP archives as .npz files use them: members STORED or DEFLATED, with ZIP64 extensions.
// fibertune writes none; the tests write theirs with libzip (tests/support/npz_writer.h). The
// reader is our own rather than libzip's because it reads a mapped file in place, charges one
// decode budget across all members (core/limits.h), is fuzzed (fuzz/npy_fuzz.cpp) and builds in
// the minimal configuration, which has zlib but not libzip and its other codecs.
//
// ref: PKWARE APPNOTE.TXT 6.3 — local file headers (4.3.7), central directory (4.3.12), end of
// central directory record (4.3.16), ZIP64 end record and locator (4.3.14, 4.3.15) and the
// ZIP64 extended information extra field (4.5.3). Encrypted members, multi-disk archives and
// compression methods other than 0 (stored) and 8 (deflated) are rejected.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/limits.h"

namespace fibertune::numpy {

struct ZipEntry {
  std::string name;
  uint16_t method = 0;  // 0 stored, 8 deflated
  uint32_t crc32 = 0;
  uint64_t compressed_size = 0;
  uint64_t uncompressed_size = 0;
  uint64_t local_header_offset = 0;
};

// Reads an archive held in memory (typically a MappedFile); `bytes` must outlive the reader.
// Construction parses only the central directory; read() touches one member's bytes.
//
// The archive has one decode budget (core/limits.h) for all its members together: DEFLATE lets
// each member inflate to ~1000 times its size, so many members, or one large bomb, could
// otherwise make us allocate without bound. read() is therefore not for concurrent use.
class ZipReader {
 public:
  // Throws fibertune::Error "LABEL: ..." when the end record or central directory is missing,
  // truncated, out of bounds or names a member twice.
  ZipReader(std::span<const std::byte> bytes, std::string label);

  const std::string& label() const { return label_; }
  // In central-directory order.
  const std::vector<ZipEntry>& entries() const { return entries_; }
  // nullptr if absent.
  const ZipEntry* find(std::string_view name) const;
  // The member's contents, inflated if needed and CRC-checked. Throws "LABEL: member 'X': ..."
  // on a bad local header, data out of bounds, an unsupported method or a CRC mismatch, and
  // "LABEL: member 'X' needs N more bytes, over the decode budget ..." when its uncompressed
  // size is more than the archive's budget has left. Each member of entries() is charged once:
  // reading it again (the caller's choice, not the file's) does not use up the others' share.
  std::vector<std::byte> read(const ZipEntry& entry) const;

 private:
  void charge(const ZipEntry& entry) const;

  std::span<const std::byte> bytes_;
  std::string label_;
  std::vector<ZipEntry> entries_;
  std::map<std::string, size_t, std::less<>> index_;  // name -> position in entries_
  mutable DecodeBudget budget_;
  mutable std::vector<bool> charged_;  // per entry of entries_
};

}  // namespace fibertune::numpy
