// make_teacher: a frozen RADIO behind the Teacher seam.
#include "core/error.h"
#include "core/log.h"
#include "models/radio.h"
#include "models/seeded_init.h"
#include "models/teacher.h"
#include "nn/shape_of.h"

namespace fibertune {
namespace {

namespace F = torch::nn::functional;

class RadioTeacher : public Teacher {
 public:
  RadioTeacher(std::string name, Radio radio, int64_t resolution)
      : name_(std::move(name)), radio_(std::move(radio)), resolution_(resolution) {}

  std::string name() const override { return name_; }
  int64_t dim() const override { return radio_->dim(); }
  int64_t resolution() const override { return resolution_; }
  int64_t tokens(int64_t image_size) const override {
    check(image_size > 0, name_, ": image size must be positive, got ", image_size);
    return radio_->num_tokens(resolution_, resolution_);
  }

  torch::Tensor encode(const torch::Tensor& images) override {
    check(images.defined() && images.dim() == 4 && images.size(1) == 3 && images.size(2) == images.size(3) &&
              images.size(2) > 0 && images.is_floating_point(),
          name_, ": teacher images must be float [B, 3, S, S] in [-1, 1], got ",
          images.defined() ? std::string(c10::toString(images.scalar_type())) + " " : "", shape_of(images));
    const auto dev = device();
    check(images.device() == dev, name_, ": teacher images are on ", images.device(), ", the teacher on ", dev);
    torch::NoGradGuard no_grad;
    radio_->eval();
    // RADIO's input convention is [0, 1]; the resize runs in float32 whatever the model dtype.
    auto x = (images.to(torch::kFloat) + 1) / 2;
    if (x.size(2) != resolution_) {
      // Bilinear as PyTorch's F.interpolate(mode="bilinear", align_corners=False); antialiasing
      // when downscaling keeps fine policy-image detail from aliasing into the teacher's
      // patches (tests/fixtures/models/make_teacher_resize.py is the reference). LibTorch
      // 1.13's C++ interpolate has the option (InterpolateFuncOptions::antialias), as 2.x does.
      x = F::interpolate(x, F::InterpolateFuncOptions()
                                .size(std::vector<int64_t>{resolution_, resolution_})
                                .mode(torch::kBilinear)
                                .align_corners(false)
                                .antialias(resolution_ < x.size(2)));
    }
    return radio_->encode(x).to(torch::kFloat);
  }

  void to(const torch::Device& device) override { radio_->to(device); }

 private:
  torch::Device device() const { return radio_->model->patch_generator->pos_embed.device(); }

  std::string name_;
  Radio radio_;
  int64_t resolution_;
};

}  // namespace

std::unique_ptr<Teacher> make_teacher(const TeacherOptions& options, int64_t policy_image_size) {
  const auto radio_opts = radio_options(options.name);
  const int64_t p = radio_opts.patch_size;
  int64_t resolution = options.image_size;
  if (resolution == 0) {
    check(policy_image_size >= p, "teacher.image_size 0 takes the policy's image size rounded down to ", options.name,
          "'s patch size ", p, ", but the policy's image size is ", policy_image_size);
    resolution = policy_image_size / p * p;
  }
  check(resolution > 0 && resolution % p == 0, "teacher.image_size ", resolution, " must be a positive multiple of ",
        options.name, "'s patch size ", p);
  torch::ScalarType dtype = torch::kFloat;
  if (options.dtype == "bfloat16") {
    dtype = torch::kBFloat16;
  } else {
    check(options.dtype == "float32", "teacher.dtype '", options.dtype,
          "' is not supported (known: float32, bfloat16)");
  }

  Radio radio{nullptr};
  if (options.weights.empty()) {
    log_warn("teacher: ", options.name, " initialised at random from teacher.init_seed ", options.init_seed,
             "; a random teacher is meaningless and only for tests (set teacher.weights)");
    const SeededDefaultGenerator seeded(options.init_seed);
    radio = Radio(radio_opts);
  } else {
    RadioLoadReport report;
    radio = load_radio(options.weights, radio_opts, &report);
    log_info("teacher: loaded ", options.name, " from ", options.weights.string(), " (", report.loaded, " tensors, ",
             report.ignored.size(), " ignored)");
  }
  radio->to(dtype);
  // Frozen whatever the loader did.
  for (auto& param : radio->parameters()) param.set_requires_grad(false);
  radio->eval();
  return std::make_unique<RadioTeacher>(options.name, std::move(radio), resolution);
}

}  // namespace fibertune
