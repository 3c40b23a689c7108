#include <gtest/gtest.h>

#include <cmath>

#include "io/numpy/pickle.h"
#include "numpy_test_support.h"
#include "support/test_support.h"

namespace fibertune::numpy {
namespace {

using testing::expect_error;
using testing::fixture;
using testing::to_bytes;

PyValue unpickle_text(std::string_view bytes) { return unpickle(to_bytes(bytes), "test.pkl"); }

std::vector<std::string> strings(const std::vector<PyValue>& values) {
  std::vector<std::string> out;
  for (const PyValue& value : values) out.push_back(value.as_str());
  return out;
}

TEST(PickleTest, ReadsCalvinLanguageAnnotations) {
  const PyValue file = read_object_npy(fixture("auto_lang_ann.npy"));
  EXPECT_TRUE(file.as_object_array().shape.empty());
  const PyValue& ann = file.item();
  const PyValue& language = ann["language"];
  EXPECT_EQ(strings(language["ann"].as_list()),
            (std::vector<std::string>{"open the drawer", "push the blue block left", "lift the red block"}));
  EXPECT_EQ(strings(language["task"].as_list()),
            (std::vector<std::string>{"open_drawer", "push_blue_block_left", "lift_red_block"}));
  const Array& emb = language["emb"].as_array();
  ASSERT_EQ(emb.shape(), (std::vector<int64_t>{3, 1, 384}));
  const auto values = emb.values<float>();
  for (int i = 0; i < 3 * 384; ++i) ASSERT_EQ(values[i], static_cast<float>(i / 256.0)) << i;
  EXPECT_TRUE(ann["info"]["episodes"].as_list().empty());
  const auto& indx = ann["info"]["indx"].as_list();
  ASSERT_EQ(indx.size(), 3u);
  EXPECT_EQ(indx[1].as_tuple().at(0).as_int(), 65);
  EXPECT_EQ(indx[2].as_tuple().at(1).as_int(), 200);
  expect_error([&] { ann["missing"]; }, {"no key 'missing' (keys: 'language', 'info')"});
  expect_error([&] { ann["info"].as_list(); }, {"pickled value is a dict, not a list"});
}

// plain_data() in make_fixtures.py.
void expect_plain_data(const PyValue& data) {
  EXPECT_TRUE(data["none"].is_none());
  EXPECT_TRUE(data["true"].as_bool());
  EXPECT_FALSE(data["false"].as_bool());
  std::vector<int64_t> ints;
  for (const PyValue& value : data["ints"].as_list()) ints.push_back(value.as_int());
  EXPECT_EQ(ints, (std::vector<int64_t>{0, 255, 256, 65535, 65536, -1, -(int64_t{1} << 31), int64_t{1} << 31,
                                        int64_t{1} << 40, -(int64_t{1} << 40), INT64_MAX, INT64_MIN}));
  EXPECT_EQ(data["float"].as_float(), -1.25);
  EXPECT_EQ(data["text"].as_str(), "h\xc3\xa9llo \xe2\x9c\x93");
  EXPECT_EQ(data["empty"].as_str(), "");
  const auto& tuple = data["tuple"].as_tuple();
  ASSERT_EQ(tuple.size(), 3u);
  EXPECT_EQ(tuple[1].as_str(), "two");
  EXPECT_EQ(tuple[2].as_float(), 3.0);
  EXPECT_TRUE(data["empty_tuple"].as_tuple().empty());
  const auto& nested = data["nested"].as_list();
  EXPECT_TRUE(nested[1].as_list()[0].as_list().empty());
  EXPECT_TRUE(nested[2]["k"].as_tuple()[0].is_none());
  const PyDict& int_keys = data["int_keys"].as_dict();
  EXPECT_EQ(int_keys.at(int64_t{1}).as_str(), "one");
  EXPECT_EQ(int_keys.at(int64_t{-2}).as_str(), "minus two");
  const auto& shared = data["shared"].as_list();  // one list referenced twice through the memo
  ASSERT_EQ(shared.size(), 2u);
  EXPECT_EQ(shared[1].as_list()[1].as_int(), 2);
}

void expect_numpy_data(const PyValue& data) {
  expect_plain_data(data);
  const auto& bytes = data["bytes"].as_bytes().data;
  EXPECT_EQ(testing::to_string(bytes), std::string("\x00\xff\x10", 3));
  EXPECT_EQ(data["f32"].as_array().item<float>(), 1.5f);
  EXPECT_EQ(data["i64"].as_array().item<int64_t>(), -7);
  EXPECT_EQ(data["flag"].as_array().item<bool>(), true);
  const Array& fortran = data["fortran"].as_array();
  EXPECT_EQ(fortran.shape(), (std::vector<int64_t>{2, 3}));
  for (int i = 0; i < 6; ++i) EXPECT_EQ(fortran.values<double>()[i], i);
  const Array& big = data["big_endian"].as_array();
  for (int i = 0; i < 4; ++i) EXPECT_EQ(big.values<int32_t>()[i], i);
  const PyObjectArray& objects = data["objects"].as_object_array();
  EXPECT_EQ(objects.shape, (std::vector<int64_t>{3}));
  EXPECT_EQ(objects.items[0].as_str(), "a");
  EXPECT_EQ(objects.items[1].as_int(), 1);
  EXPECT_TRUE(objects.items[2].is_none());
  EXPECT_EQ(data["empty_array"].as_array().shape(), (std::vector<int64_t>{0, 2}));
}

TEST(PickleTest, ReadsNumPyObjectsAtProtocol3) {
  expect_numpy_data(read_object_npy(fixture("pickle_numpy_p3.npy")).item());
}

TEST(PickleTest, ReadsNumPyObjectsAtProtocol4) {
  expect_numpy_data(read_object_npy(fixture("pickle_numpy_p4.npy")).item());
}

TEST(PickleTest, ReadsPlainDataAtProtocol5) {
  const PyValue data = read_object_npy(fixture("pickle_plain_p5.npy")).item();
  expect_plain_data(data);
  EXPECT_EQ(data["bytes"].as_bytes().data.size(), 3u);
}

TEST(PickleTest, ReadsPlainDataAtProtocol2) {
  const auto bytes = fibertune::testing::read_bytes(fixture("plain_p2.pkl"));
  expect_plain_data(unpickle_text(bytes));
}

TEST(PickleTest, RefusesForbiddenGlobals) {
  expect_error([] { read_object_npy(fixture("forbidden_global.npy")); },
               {"refusing pickle global 'os.system' in ", "forbidden_global.npy",
                ": only numpy.core.multiarray._reconstruct", "are allowed"});
  const auto bytes = fibertune::testing::read_bytes(fixture("forbidden_stack_global.pkl"));
  expect_error([&] { unpickle_text(bytes); }, {"refusing pickle global 'builtins.eval' in test.pkl"});
}

TEST(PickleTest, RejectsMalformedPickles) {
  using namespace std::string_literals;  // the opcodes below contain NUL bytes
  const std::string proto = "\x80\x03";
  expect_error([&] { unpickle_text(proto + "a."); }, {"test.pkl: pickle offset 2: pickle stack underflow"});
  expect_error([&] { unpickle_text(proto + "N"); }, {"truncated pickle (no STOP opcode)"});
  expect_error(
      [&] {
        unpickle_text(proto +
                      "X\x10\x00\x00\x00"
                      "abc."s);
      },
      {"truncated pickle"});
  expect_error([&] { unpickle_text(proto + "I1\n."); }, {"unsupported pickle opcode 0x49 ('I')"});
  expect_error([&] { unpickle_text(proto + "\x81."); }, {"unsupported pickle opcode 0x81"});
  expect_error([&] { unpickle_text("\x80\x06N."); }, {"unsupported pickle protocol 6"});
  expect_error([&] { unpickle_text(proto + "h\x05."); }, {"memo key 5 was never stored"});
  expect_error([&] { unpickle_text(proto + "Nt."); }, {"no MARK"});
  expect_error([&] { unpickle_text(proto + "(N"); }, {"truncated"});
  expect_error(
      [&] {
        unpickle_text(proto +
                      "]q\x00h\x00"
                      "a."s);
      },
      {"reference cycle"});
  expect_error(
      [&] {
        unpickle_text(proto +
                      "}(]N"
                      "u.");
      },
      {"dict key must be a str or an int"});
  expect_error([&] { unpickle_text(proto + "N]a."); }, {"expected a list to APPEND to"});
  expect_error([&] { unpickle_text(proto + "\x8a\x09" + std::string(9, '\x01') + "."); }, {"does not fit in 64 bits"});
  expect_error([&] { unpickle_text(proto + "cnumpy\ndtype\nNR."); }, {"expected an argument tuple"});
  expect_error([&] { unpickle_text(proto + "cnumpy\nndarray\n)R."); }, {"only be rebuilt through _reconstruct"});
  // Deep nesting: 300 lists, each appended into the previous.
  std::string deep = proto;
  for (int i = 0; i < 300; ++i) deep += "]";
  for (int i = 0; i < 299; ++i) deep += "a";
  expect_error([&] { unpickle_text(deep + "."); }, {"nests deeper than 200"});
  // Doubling through the memo: each list holds the previous one twice.
  std::string doubling = proto + "N";
  for (int i = 0; i < 40; ++i) doubling += "q\x00h\x00\x86"s;
  expect_error([&] { unpickle_text(doubling + "."); }, {"expand to more than"});
  // A well-formed pickle: (1, 'a', 2.5, None) through MARK/TUPLE and BINFLOAT.
  const PyValue tuple = unpickle_text(proto +
                                      "(K\x01X\x01\x00\x00\x00"
                                      "aG@\x04\x00\x00\x00\x00\x00\x00Nt."s);
  EXPECT_EQ(tuple.as_tuple().at(2).as_float(), 2.5);
}

// Pickle opcodes for a str and an int, as protocol 4 writes them.
std::string short_str(std::string_view text) {
  std::string out = "\x8c";
  out += static_cast<char>(text.size());
  out.append(text);
  return out;
}
std::string int32(int32_t value) {
  std::string out = "J";
  out.append(reinterpret_cast<const char*>(&value), 4);
  return out;
}

TEST(PickleTest, RefusesOpcodeRunsPastTheDecodeBudget) {
  // Each one-byte NONE makes an object, each one-byte MEMOIZE a memo entry: both cost many
  // times their size, so a run of them meets the budget (here 4 x the pickle's size) long
  // before the end of the pickle.
  ScopedLimits lowered;
  lowered->decode_floor_bytes = 1 << 20;
  lowered->decode_max_ratio = 4;
  const std::string proto = "\x80\x04";
  const std::string nones = proto + std::string(1'000'000, 'N') + ".";
  expect_error([&] { unpickle_text(nones); },
               {"test.pkl: pickle offset ", ": a new object needs ",
                " more bytes, over the decode budget of 4000012 bytes for a file of 1000003 bytes",
                "(the decode_max_ratio limit; raise it with --limit decode_max_ratio=N)"});
  const std::string memo = proto + "N" + std::string(1'000'000, '\x94') + ".";
  expect_error([&] { unpickle_text(memo); }, {"test.pkl: pickle offset ", ": a memo entry needs "});
  // What fits the budget still loads.
  const PyValue list = unpickle_text(proto + "](" + std::string(1000, 'N') + "e.");
  ASSERT_EQ(list.as_list().size(), 1000u);
  EXPECT_TRUE(list.as_list()[999].is_none());
}

TEST(PickleTest, LoadsADictOf200000DistinctKeys) {
  std::string pickle = "\x80\x04}(";
  // Keys spelled with append(): GCC 12 warns falsely (-Wrestrict) about "k" + std::string.
  const auto key = [](int32_t i) { return std::string("k").append(std::to_string(i)); };
  for (int32_t i = 0; i < 200'000; ++i) pickle += short_str(key(i)) + int32(i);
  const PyValue value = unpickle_text(pickle + "u.");
  const auto& entries = value.as_dict().entries;
  ASSERT_EQ(entries.size(), 200'000u);
  for (int32_t i = 0; i < 200'000; ++i) {
    ASSERT_EQ(std::get<std::string>(entries[i].key), key(i));
    ASSERT_EQ(entries[i].value.as_int(), i);
  }
}

TEST(PickleTest, RepeatedDictKeysKeepTheirFirstPlaceAndTakeTheLastValue) {
  // {'a': 1, 'b': 2, 'a': 3, 7: 4, 7: 5} through SETITEMS and SETITEM, as Python builds it.
  const PyValue value =
      unpickle_text("\x80\x04}(" + short_str("a") + int32(1) + short_str("b") + int32(2) + short_str("a") + int32(3) +
                    "u" + int32(7) + int32(4) + "s" + int32(7) + int32(5) + "s.");
  const auto& entries = value.as_dict().entries;
  ASSERT_EQ(entries.size(), 3u);
  EXPECT_EQ(std::get<std::string>(entries[0].key), "a");
  EXPECT_EQ(entries[0].value.as_int(), 3);
  EXPECT_EQ(std::get<std::string>(entries[1].key), "b");
  EXPECT_EQ(entries[1].value.as_int(), 2);
  EXPECT_EQ(std::get<int64_t>(entries[2].key), 7);
  EXPECT_EQ(entries[2].value.as_int(), 5);
}

// _reconstruct(ndarray, (0,), b'b'): an array waiting for BUILD.
std::string pending_array() {
  using namespace std::string_literals;  // the opcodes contain a NUL byte
  return "cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\nK\x00\x85"
         "C\x01"
         "b\x87R"s;
}

TEST(PickleTest, TransposesFortranOrderObjectArrays) {
  // An object array of shape (2, 1, 3) in Fortran order whose elements are their Fortran
  // indices, with dtype('O8') rebuilt as NumPy pickles it.
  const std::string dtype = "cnumpy\ndtype\n" + short_str("O8") + "\x89\x88\x87R(K\x03" + short_str("|") +
                            "NNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK?tb";
  std::string items = "](";
  for (int32_t f = 0; f < 6; ++f) items += int32(f);
  const PyValue value =
      unpickle_text("\x80\x04" + pending_array() + "(K\x01(K\x02K\x01K\x03t" + dtype + "\x88" + items + "etb.");
  const PyObjectArray& array = value.as_object_array();
  EXPECT_EQ(array.shape, (std::vector<int64_t>{2, 1, 3}));
  std::vector<int64_t> c_order;
  for (const PyValue& item : array.items) c_order.push_back(item.as_int());
  EXPECT_EQ(c_order, (std::vector<int64_t>{0, 2, 4, 1, 3, 5}));
}

TEST(PickleTest, RefusesArraysOfTooManyDimensionsAndDeepNesting) {
  std::string shape = "(";
  for (int i = 0; i < 65; ++i) shape += "K\x01";
  expect_error([&] { unpickle_text("\x80\x04" + pending_array() + "(K\x01" + shape + "tNNNtb."); },
               {"test.pkl: pickle offset ", ": shape has 65 dimensions, more than 64",
                "(the npy_max_dims limit; raise it with --limit npy_max_dims=N)"});
  ScopedLimits depth;
  depth->pickle_max_depth = 5;
  const std::string five = "\x80\x04]]]]]aaaa.";  // the root and four levels below it
  EXPECT_EQ(unpickle_text(five).as_list().size(), 1u);
  expect_error([&] { unpickle_text("\x80\x04]]]]]]]aaaaaa."); },
               {"test.pkl: pickle nests deeper than 5 levels",
                "(the pickle_max_depth limit; raise it with --limit pickle_max_depth=N)"});
}

TEST(PickleTest, RejectsNonObjectNpy) {
  expect_error([] { read_object_npy(fixture("dtype_f4.npy")); }, {"dtype_f4.npy: dtype <f4 is not an object array"});
}

}  // namespace
}  // namespace fibertune::numpy
