// SentencePiece tokenizer (the PaliGemma tokenizer of pi0.5, or the tiny model in
// assets/tokenizer/), through libsentencepiece.
//
// BOS handling follows PaliGemma as openpi uses it (ref: openpi src/openpi/models/tokenizer.py
// PaligemmaTokenizer.tokenize: `encode(prompt, add_bos=True)`, no EOS): encode() prepends the
// model's bos id when asked and never appends eos. SentencePiece is optional at build time; a
// build without it still links, and Tokenizer::load then fails with one line saying so.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

namespace fibertune {

class Tokenizer {
 public:
  // Whether this build has SentencePiece (Debian: libsentencepiece-dev).
  static bool available();

  // Loads a SentencePiece .model file. Throws fibertune::Error naming the file when it is
  // missing or not a SentencePiece model, or when the build has no SentencePiece.
  static Tokenizer load(const std::filesystem::path& path);

  // Token ids of `text`, preceded by bos_id() when add_bos. Encoding is exact (no sampling).
  std::vector<int> encode(std::string_view text, bool add_bos = true) const;
  // The text of `ids`; bos, eos and pad ids decode to nothing. Throws naming an id outside
  // [0, vocab_size()).
  std::string decode(const std::vector<int>& ids) const;

  int vocab_size() const;
  int bos_id() const;  // PaliGemma: 2
  int eos_id() const;  // PaliGemma: 1
  int pad_id() const;  // PaliGemma: 0; the id padded prompts are filled with
  int unk_id() const;
  // The piece string of `id` (e.g. "▁the", "<0x0A>"); throws outside the vocabulary.
  std::string piece(int id) const;
  const std::filesystem::path& path() const { return path_; }

  struct Impl;

 private:
  Tokenizer(std::filesystem::path path, std::shared_ptr<const Impl> impl);

  std::filesystem::path path_;
  std::shared_ptr<const Impl> impl_;
};

}  // namespace fibertune
