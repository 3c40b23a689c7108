// SentencePiece tokenizer on the tiny model in assets/tokenizer/. Reference ids come from
// SentencePiece's own command-line encoder, e.g.
//   printf 'pick up the red block\n' | spm_encode --model=assets/tokenizer/tiny.model --output_format=id
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "core/error.h"
#include "models/tokenizer.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::error_of;

const std::filesystem::path kTinyModel =
    std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / ".." / ".." / "assets" / "tokenizer" / "tiny.model";

class TokenizerTest : public testing::TempDirTest {
 protected:
  void SetUp() override {
    if (!Tokenizer::available()) GTEST_SKIP() << "this build has no SentencePiece (libsentencepiece-dev)";
    TempDirTest::SetUp();
  }
};

TEST_F(TokenizerTest, SpecialIdsFollowPaliGemma) {
  const auto tok = Tokenizer::load(kTinyModel);
  EXPECT_EQ(tok.vocab_size(), 768);
  EXPECT_EQ(tok.pad_id(), 0);
  EXPECT_EQ(tok.eos_id(), 1);
  EXPECT_EQ(tok.bos_id(), 2);
  EXPECT_EQ(tok.unk_id(), 3);
  EXPECT_EQ(tok.piece(14), "<0x0A>");  // byte fallback: 4 specials, then bytes 0x00..0xFF
}

TEST_F(TokenizerTest, IdsMatchSentencePieceEncoder) {
  const auto tok = Tokenizer::load(kTinyModel);
  EXPECT_EQ(tok.encode("pick up the red block", false), (std::vector<int>{411, 354, 262, 340, 379}));
  // BOS first, no EOS (PaliGemma as openpi calls it: encode(add_bos=True)).
  EXPECT_EQ(tok.encode("pick up the red block"), (std::vector<int>{2, 411, 354, 262, 340, 379}));
  // A pi0.5 prompt: the newline has no piece of its own and falls back to its byte.
  std::vector<int> prompt = {282, 744, 477, 354, 262, 443, 757, 284, 744, 725, 752,
                             725, 728, 736, 750, 725, 736, 740, 740, 313, 728, 758};
  prompt.push_back(14);
  for (int id : {283, 744, 725}) prompt.push_back(id);
  EXPECT_EQ(tok.encode("Task: pick up the cube, State: 0 128 255 -1;\nAction: ", false), prompt);
  // Digits are split one per piece.
  EXPECT_EQ(tok.encode("255", false).size(), 3u);
  EXPECT_TRUE(tok.encode("", false).empty());
  EXPECT_EQ(tok.encode(""), (std::vector<int>{2}));
}

TEST_F(TokenizerTest, DecodeInvertsEncode) {
  const auto tok = Tokenizer::load(kTinyModel);
  for (const std::string text :
       {"pick up the red block", "Task: put the bowl, State: 0 -1 255;\nAction: ", "  two  spaces  ",
        "tabs\tand\nnewlines\n", "caf\xc3\xa9 \xe6\x97\xa5\xe6\x9c\xac", "UPPER_case 0.5", ""}) {
    EXPECT_EQ(tok.decode(tok.encode(text, false)), text);
    EXPECT_EQ(tok.decode(tok.encode(text, true)), text);  // BOS decodes to nothing
  }
  EXPECT_EQ(tok.decode({tok.bos_id(), 411, tok.eos_id(), tok.pad_id()}), tok.decode({411}));
}

TEST_F(TokenizerTest, Errors) {
  EXPECT_NE(error_of([&] { Tokenizer::load(dir_ / "absent.model"); }).find("no such tokenizer model file"),
            std::string::npos);
  testing::write_bytes(dir_ / "junk.model", "not a model");
  EXPECT_NE(error_of([&] { Tokenizer::load(dir_ / "junk.model"); }).find("not a SentencePiece model"),
            std::string::npos);
  const auto tok = Tokenizer::load(kTinyModel);
  EXPECT_NE(error_of([&] {
              tok.decode({5, 768});
            }).find("token id 768 is outside the vocabulary [0, 768)"),
            std::string::npos);
  EXPECT_NE(error_of([&] { tok.piece(-1); }).find("outside the vocabulary"), std::string::npos);
}

TEST(TokenizerUnavailable, LoadSaysWhy) {
  if (Tokenizer::available()) GTEST_SKIP() << "this build has SentencePiece";
  EXPECT_NE(error_of([] { Tokenizer::load(kTinyModel); }).find("no SentencePiece"), std::string::npos);
}

}  // namespace
}  // namespace fibertune
