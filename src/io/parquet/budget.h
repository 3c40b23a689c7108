// The decode budget of one Parquet file: core/limits.h's DecodeBudget, which the footer decoder,
// the schema and every page charge for what they are about to allocate, together with the place
// in the file (footer, column, row group, page) that its error names.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "core/error.h"
#include "core/limits.h"

namespace fibertune::parquet {

// A file's decode budget ran out. The message is already complete ("parquet: FILE: column 'x'
// row group 0: page at chunk offset 4: ..."), so the catch blocks that prefix that context to
// other errors rethrow this one unchanged.
class OverBudget : public Error {
 public:
  using Error::Error;
};

class Budget {
 public:
  Budget(std::string file, uint64_t file_bytes) : file_(file), budget_(std::move(file), file_bytes) {}

  // Names the part of the file decoded next ("footer", "column 'x' row group 0: page at chunk
  // offset 4") in the errors of take().
  void at(std::string where) { where_ = std::move(where); }
  const std::string& where() const { return where_; }

  // Takes `bytes` before they are allocated. Past the allowance, throws OverBudget: "parquet:
  // FILE: WHERE: WHAT needs N more bytes, over the decode budget of M bytes for a file of S bytes
  // (the decode_floor_bytes or decode_max_ratio limit; ...)".
  void take(uint64_t bytes, std::string_view what);
  // The same for `count` values of `width` bytes each; WHAT then reads "WHAT (COUNT x WIDTH
  // bytes)". A product that overflows 64 bits is refused, not wrapped.
  void take(uint64_t count, uint64_t width, std::string_view what);

 private:
  std::string placed(std::string_view what) const;  // "WHERE: WHAT"

  std::string file_;
  DecodeBudget budget_;
  std::string where_;
};

}  // namespace fibertune::parquet
