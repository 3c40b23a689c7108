#include "models/tokenizer.h"

#include "core/error.h"

#ifdef FIBERTUNE_HAVE_SENTENCEPIECE
#include <dlfcn.h>
#include <sentencepiece_processor.h>

#include <new>
#endif

namespace fibertune {

#ifdef FIBERTUNE_HAVE_SENTENCEPIECE

// Debian's libsentencepiece.so carries its own copy of protobuf-lite and exports it; linked
// into a program that also loads LibTorch's libprotobuf.so, the two interpose each other's
// symbols and the program crashes in static initialisation, before main(). So the library is
// not linked: it is dlopen()ed with RTLD_LOCAL | RTLD_DEEPBIND, which keeps its protobuf
// private to it. The processor is then used only through its virtual functions (resolved
// through its vtable, no symbols), plus three exported functions looked up by name: the
// constructor, and the destructor and message of util::Status. The header is the one the
// library was built with (same package), so the class layout and vtable order match.
namespace {

using Processor = sentencepiece::SentencePieceProcessor;
using Status = sentencepiece::util::Status;

struct Library {
  void (*construct)(Processor*) = nullptr;          // SentencePieceProcessor::SentencePieceProcessor()
  void (*destroy_status)(Status*) = nullptr;        // util::Status::~Status()
  const char* (*message)(const Status*) = nullptr;  // util::Status::error_message()
  std::string error;
};

const Library& library() {
  static const Library lib = [] {
    Library l;
    void* handle = nullptr;
    std::string tried;
    for (const char* name : {FIBERTUNE_SENTENCEPIECE_LIBRARY, "libsentencepiece.so.0", "libsentencepiece.so"}) {
      handle = dlopen(name, RTLD_NOW | RTLD_LOCAL | RTLD_DEEPBIND);
      if (handle) break;
      tried += std::string(tried.empty() ? "" : "; ") + dlerror();
    }
    if (!handle) {
      l.error = "cannot load libsentencepiece (" + tried + ")";
      return l;
    }
    l.construct =
        reinterpret_cast<void (*)(Processor*)>(dlsym(handle, "_ZN13sentencepiece22SentencePieceProcessorC1Ev"));
    l.destroy_status = reinterpret_cast<void (*)(Status*)>(dlsym(handle, "_ZN13sentencepiece4util6StatusD1Ev"));
    l.message = reinterpret_cast<const char* (*)(const Status*)>(
        dlsym(handle, "_ZNK13sentencepiece4util6Status13error_messageEv"));
    if (!l.construct || !l.destroy_status || !l.message)
      l.error = "libsentencepiece lacks the SentencePieceProcessor / util::Status symbols this build expects";
    return l;
  }();
  return lib;
}

// A util::Status returned by a virtual call, destroyed through the library (its destructor is
// not linked). The prvalue initialises the storage directly (guaranteed copy elision).
class StatusHolder {
 public:
  template <typename F>
  explicit StatusHolder(F&& call) {
    new (storage_) Status(call());
  }
  ~StatusHolder() { library().destroy_status(get()); }
  StatusHolder(const StatusHolder&) = delete;
  StatusHolder& operator=(const StatusHolder&) = delete;

  bool ok() const { return get()->ok(); }  // inline in the header
  std::string message() const { return library().message(get()); }

 private:
  Status* get() const { return std::launder(reinterpret_cast<Status*>(const_cast<unsigned char*>(storage_))); }
  alignas(Status) unsigned char storage_[sizeof(Status)];
};

}  // namespace

struct Tokenizer::Impl {
  Impl() {
    memory = static_cast<Processor*>(::operator new(sizeof(Processor)));
    library().construct(memory);
  }
  ~Impl() {
    memory->~Processor();  // virtual: the library's destructor
    ::operator delete(memory);
  }
  Impl(const Impl&) = delete;
  Impl& operator=(const Impl&) = delete;

  const Processor& processor() const { return *memory; }
  Processor& processor() { return *memory; }

  Processor* memory = nullptr;
};

bool Tokenizer::available() { return library().error.empty(); }

Tokenizer Tokenizer::load(const std::filesystem::path& path) {
  check(library().error.empty(), path.string(), ": ", library().error);
  check(std::filesystem::is_regular_file(path), path.string(), ": no such tokenizer model file");
  auto impl = std::make_shared<Impl>();
  const std::string file = path.string();
  const StatusHolder status([&] { return impl->processor().Load(file); });
  check(status.ok(), file, ": not a SentencePiece model (", status.message(), ")");
  return Tokenizer(path, std::move(impl));
}

std::vector<int> Tokenizer::encode(std::string_view text, bool add_bos) const {
  std::vector<int> ids;
  const StatusHolder status([&] { return impl_->processor().Encode(text, &ids); });
  check(status.ok(), path_.string(), ": cannot encode text (", status.message(), ")");
  if (add_bos) ids.insert(ids.begin(), bos_id());
  return ids;
}

std::string Tokenizer::decode(const std::vector<int>& ids) const {
  const int n = vocab_size();
  for (const int id : ids)
    check(id >= 0 && id < n, path_.string(), ": token id ", id, " is outside the vocabulary [0, ", n, ")");
  std::string text;
  const StatusHolder status([&] { return impl_->processor().Decode(ids, &text); });
  check(status.ok(), path_.string(), ": cannot decode ids (", status.message(), ")");
  return text;
}

int Tokenizer::vocab_size() const { return impl_->processor().GetPieceSize(); }
int Tokenizer::bos_id() const { return impl_->processor().bos_id(); }
int Tokenizer::eos_id() const { return impl_->processor().eos_id(); }
int Tokenizer::pad_id() const { return impl_->processor().pad_id(); }
int Tokenizer::unk_id() const { return impl_->processor().unk_id(); }

std::string Tokenizer::piece(int id) const {
  check(id >= 0 && id < vocab_size(), path_.string(), ": token id ", id, " is outside the vocabulary [0, ",
        vocab_size(), ")");
  return impl_->processor().IdToPiece(id);
}

#else  // no SentencePiece in this build

struct Tokenizer::Impl {};

bool Tokenizer::available() { return false; }

Tokenizer Tokenizer::load(const std::filesystem::path& path) {
  fail(path.string(), ": this build has no SentencePiece (install libsentencepiece-dev and reconfigure)");
}

std::vector<int> Tokenizer::encode(std::string_view, bool) const { return {}; }
std::string Tokenizer::decode(const std::vector<int>&) const { return {}; }
int Tokenizer::vocab_size() const { return 0; }
int Tokenizer::bos_id() const { return -1; }
int Tokenizer::eos_id() const { return -1; }
int Tokenizer::pad_id() const { return -1; }
int Tokenizer::unk_id() const { return -1; }
std::string Tokenizer::piece(int) const { return {}; }

#endif

Tokenizer::Tokenizer(std::filesystem::path path, std::shared_ptr<const Impl> impl)
    : path_(std::move(path)), impl_(std::move(impl)) {}

}  // namespace fibertune
