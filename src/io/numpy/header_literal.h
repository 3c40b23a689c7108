// The Python literal that forms a .npy header, parsed strictly.
//
// ref: numpy.lib.format — the header is repr() of a dict such as
// {'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), } and NumPy reads it with
// ast.literal_eval. We accept only the literals such a dict is made of: dicts with string keys,
// tuples, quoted strings without escapes, integers (with the 'L' suffix Python 2 wrote) and
// True/False, nested at most a few levels deep.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace fibertune::numpy {

struct LiteralEntry;

struct Literal {
  enum class Kind { kString, kInteger, kBoolean, kTuple, kDict };

  Kind kind = Kind::kInteger;
  std::string text;                   // String
  int64_t integer = 0;                // Integer
  bool boolean = false;               // Boolean
  std::vector<Literal> items;         // Tuple
  std::vector<LiteralEntry> entries;  // Dict, in source order
};

struct LiteralEntry {
  std::string key;
  Literal value;
};

// Parses `source` as exactly one literal surrounded by optional whitespace. Throws
// fibertune::Error "CONTEXT: malformed header literal at column N: WHAT" otherwise.
Literal parse_literal(std::string_view source, const std::string& context);

}  // namespace fibertune::numpy
