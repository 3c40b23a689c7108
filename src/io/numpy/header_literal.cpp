#include "io/numpy/header_literal.h"

#include <limits>

#include "core/error.h"

namespace fibertune::numpy {

namespace {

// Real headers nest two levels (a tuple inside the dict); the bound keeps hostile input from
// recursing deeply.
constexpr int kMaxDepth = 8;

class LiteralParser {
 public:
  LiteralParser(std::string_view source, const std::string& context) : source_(source), context_(context) {}

  Literal parse_document() {
    Literal value = parse_value(0);
    skip_space();
    if (pos_ != source_.size()) error("unexpected text after the literal");
    return value;
  }

 private:
  [[noreturn]] void error(std::string_view what) const {
    fail(context_, ": malformed header literal at column ", pos_ + 1, ": ", what);
  }

  void skip_space() {
    while (pos_ < source_.size() &&
           (source_[pos_] == ' ' || source_[pos_] == '\t' || source_[pos_] == '\n' || source_[pos_] == '\r')) {
      ++pos_;
    }
  }

  char peek() {
    skip_space();
    if (pos_ == source_.size()) error("unexpected end");
    return source_[pos_];
  }

  void expect(char c) {
    if (peek() != c) error(std::string("expected '") + c + "'");
    ++pos_;
  }

  Literal parse_value(int depth) {
    if (depth > kMaxDepth) error("nested too deeply");
    const char c = peek();
    if (c == '{') return parse_dict(depth);
    if (c == '(') return parse_tuple(depth);
    if (c == '\'' || c == '"') return string_literal(parse_string());
    if (c == '-' || (c >= '0' && c <= '9')) return parse_integer();
    if (c == '[') error("lists (structured dtypes) are not supported");
    return parse_keyword();
  }

  static Literal string_literal(std::string text) {
    Literal value;
    value.kind = Literal::Kind::kString;
    value.text = std::move(text);
    return value;
  }

  std::string parse_string() {
    const char quote = source_[pos_++];
    const size_t start = pos_;
    while (pos_ < source_.size() && source_[pos_] != quote) {
      if (source_[pos_] == '\\') error("escape sequences are not supported");
      if (source_[pos_] == '\n') error("newline inside a string");
      ++pos_;
    }
    if (pos_ == source_.size()) error("unterminated string");
    return std::string(source_.substr(start, pos_++ - start));
  }

  Literal parse_integer() {
    const bool negative = source_[pos_] == '-';
    if (negative) ++pos_;
    const size_t start = pos_;
    // Accumulate as a negative number so that INT64_MIN is representable.
    int64_t value = 0;
    while (pos_ < source_.size() && source_[pos_] >= '0' && source_[pos_] <= '9') {
      const int digit = source_[pos_] - '0';
      if (value < (std::numeric_limits<int64_t>::min() + digit) / 10) error("integer too large");
      value = value * 10 - digit;
      ++pos_;
    }
    if (pos_ == start) error("expected digits");
    if (pos_ < source_.size() && source_[pos_] == 'L') ++pos_;  // Python 2's long suffix
    if (!negative && value == std::numeric_limits<int64_t>::min()) error("integer too large");
    Literal literal;
    literal.integer = negative ? value : -value;
    return literal;
  }

  Literal parse_keyword() {
    for (const auto& [word, truth] :
         {std::pair<std::string_view, bool>{"True", true}, std::pair<std::string_view, bool>{"False", false}}) {
      if (source_.substr(pos_, word.size()) == word) {
        pos_ += word.size();
        Literal literal;
        literal.kind = Literal::Kind::kBoolean;
        literal.boolean = truth;
        return literal;
      }
    }
    error("expected a dict, tuple, string, integer, True or False");
  }

  // ref: Python tuple displays — "()" is empty, "(x,)" has one item, the comma is what makes
  // a one-item tuple, and a trailing comma is allowed after any item count.
  Literal parse_tuple(int depth) {
    expect('(');
    Literal tuple;
    tuple.kind = Literal::Kind::kTuple;
    bool saw_comma = false;
    while (peek() != ')') {
      tuple.items.push_back(parse_value(depth + 1));
      if (peek() == ',') {
        ++pos_;
        saw_comma = true;
      } else if (peek() != ')') {
        error("expected ',' or ')' in a tuple");
      }
    }
    ++pos_;
    if (tuple.items.size() == 1 && !saw_comma) error("parentheses without a comma are not a tuple");
    return tuple;
  }

  Literal parse_dict(int depth) {
    expect('{');
    Literal dict;
    dict.kind = Literal::Kind::kDict;
    while (peek() != '}') {
      const char quote = peek();
      if (quote != '\'' && quote != '"') error("dict keys must be strings");
      std::string key = parse_string();
      for (const auto& entry : dict.entries) {
        if (entry.key == key) error("duplicate key '" + key + "'");
      }
      expect(':');
      dict.entries.push_back({std::move(key), parse_value(depth + 1)});
      if (peek() == ',') {
        ++pos_;
      } else if (peek() != '}') {
        error("expected ',' or '}' in a dict");
      }
    }
    ++pos_;
    return dict;
  }

  std::string_view source_;
  const std::string& context_;
  size_t pos_ = 0;
};

}  // namespace

Literal parse_literal(std::string_view source, const std::string& context) {
  return LiteralParser(source, context).parse_document();
}

}  // namespace fibertune::numpy
