#include "io/parquet/schema.h"

#include "core/error.h"
#include "core/limits.h"
#include "io/parquet/budget.h"

namespace fibertune::parquet {
namespace {

bool is_list_annotated(const SchemaElement& e) {
  return e.converted_type == ConvertedType::kList || e.logical_type.kind == 3;
}

class SchemaWalker {
 public:
  SchemaWalker(const std::vector<SchemaElement>& elements, Budget* budget)
      : elements_(elements), budget_(budget), max_depth_(limits().parquet_max_schema_depth) {}

  std::vector<ColumnDescriptor> walk() {
    check(!elements_.empty(), "schema is empty");
    const SchemaElement& root = elements_[0];
    check(root.num_children >= 0, "schema root has ", root.num_children, " children");
    next_ = 1;
    for (int32_t i = 0; i < root.num_children; ++i) visit(1, 0, 0, 0, false);
    check(next_ == elements_.size(), "schema has ", elements_.size() - next_, " elements outside the root's tree");
    return std::move(leaves_);
  }

 private:
  void visit(int depth, int16_t def, int16_t rep, int16_t repeated_def, bool hide_name) {
    check(static_cast<uint64_t>(depth) <= max_depth_, "schema is nested deeper than ", max_depth_, " levels",
          limit_hint("parquet_max_schema_depth"));
    check(next_ < elements_.size(), "schema ends inside a group (", elements_.size(), " elements)");
    const SchemaElement& e = elements_[next_++];
    const Repetition repetition = e.repetition.value_or(Repetition::kRequired);
    if (repetition == Repetition::kOptional) ++def;
    if (repetition == Repetition::kRepeated) {
      ++def;
      ++rep;
      repeated_def = def;
    }
    schema_path_.push_back(e.name);
    if (!hide_name) names_.push_back(e.name);
    if (e.num_children == 0 && e.type) {
      add_leaf(e, def, rep, repeated_def);
    } else {
      check(e.num_children > 0, "schema group '", e.name, "' has ", e.num_children, " children and no type");
      check(static_cast<size_t>(e.num_children) <= elements_.size() - next_, "schema group '", e.name, "' declares ",
            e.num_children, " children, more than the elements left");
      // ref: LogicalTypes.md "Lists": <list-repetition> group <name> (LIST) { repeated group list
      // { <element-repetition> <element-type> element; } }, and the legacy two-level forms.
      const bool list = is_list_annotated(e) && e.num_children == 1;
      for (int32_t i = 0; i < e.num_children; ++i) {
        if (list) {
          visit_list_child(depth + 1, def, rep, repeated_def);
        } else {
          visit(depth + 1, def, rep, repeated_def, false);
        }
      }
    }
    if (!hide_name) names_.pop_back();
    schema_path_.pop_back();
  }

  // The repeated child of a LIST group. Its name is internal ("list", "array", "bag"), and so is
  // the name of its only child when it has one (the three-level "element" / "item").
  void visit_list_child(int depth, int16_t def, int16_t rep, int16_t repeated_def) {
    check(next_ < elements_.size(), "schema ends inside a list");
    const SchemaElement& r = elements_[next_];
    if (r.num_children != 1 || r.repetition != Repetition::kRepeated) {
      visit(depth, def, rep, repeated_def, true);
      return;
    }
    ++next_;
    ++def;
    ++rep;
    schema_path_.push_back(r.name);
    visit(depth + 1, def, rep, def, true);
    schema_path_.pop_back();
  }

  // Every leaf copies the names of all its ancestors, so a few long group names over many leaves
  // would cost the square of the footer's size: charged before they are copied.
  void charge_leaf() {
    if (budget_ == nullptr) return;
    uint64_t names = 0;
    for (const std::string& name : schema_path_) names += 2 * name.size() + 1;  // path, schema_path, '.'
    budget_->take(sizeof(ColumnDescriptor) + schema_path_.size() * sizeof(std::string) + names,
                  "copying the names of a schema column");
  }

  void add_leaf(const SchemaElement& e, int16_t def, int16_t rep, int16_t repeated_def) {
    charge_leaf();
    ColumnDescriptor c;
    for (const std::string& name : names_) c.path += (c.path.empty() ? "" : ".") + name;
    c.schema_path = schema_path_;
    c.type = *e.type;
    c.type_length = e.type_length;
    c.max_definition_level = def;
    c.max_repetition_level = rep;
    c.repeated_definition_level = repeated_def;
    const int16_t kind = e.logical_type.kind;
    const auto converted = static_cast<int32_t>(e.converted_type);
    if (kind == 1 || e.converted_type == ConvertedType::kUtf8) {
      c.logical = LogicalKind::kString;
    } else if (kind == 10) {
      c.logical = LogicalKind::kInteger;
      c.integer = e.logical_type.integer;
    } else if (converted >= static_cast<int32_t>(ConvertedType::kUint8) &&
               converted <= static_cast<int32_t>(ConvertedType::kInt64)) {
      // ref: UINT_8..UINT_64 are 11..14, INT_8..INT_64 are 15..18
      c.logical = LogicalKind::kInteger;
      const bool is_signed = converted >= static_cast<int32_t>(ConvertedType::kInt8);
      c.integer.is_signed = is_signed;
      c.integer.bit_width = static_cast<int8_t>(8 << ((converted - (is_signed ? 15 : 11))));
    } else if (kind != 0 || e.converted_type != ConvertedType::kNone) {
      c.logical = LogicalKind::kOther;
    }
    leaves_.push_back(std::move(c));
  }

  const std::vector<SchemaElement>& elements_;
  Budget* budget_;
  uint64_t max_depth_;
  size_t next_ = 0;
  std::vector<std::string> names_;
  std::vector<std::string> schema_path_;
  std::vector<ColumnDescriptor> leaves_;
};

}  // namespace

std::vector<ColumnDescriptor> build_schema(const std::vector<SchemaElement>& elements, Budget* budget) {
  return SchemaWalker(elements, budget).walk();
}

}  // namespace fibertune::parquet
