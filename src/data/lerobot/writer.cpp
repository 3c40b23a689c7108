#include "data/lerobot/writer.h"

#include <array>
#include <cmath>
#include <fstream>
#include <optional>
#include <set>
#include <system_error>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/log.h"
#include "core/safe_path.h"
#include "data/lerobot/columns.h"
#include "data/lerobot/episode_stats.h"
#include "data/lerobot/tables.h"
#include "data/stats.h"
#include "io/parquet/writer.h"
#include "io/png.h"

namespace fibertune {
namespace {

using Json = nlohmann::json;
namespace fs = std::filesystem;

constexpr double kBytesPerMb = 1024.0 * 1024.0;  // ref: utils.py get_file_size_in_mb

size_t element_size(const FeatureSpec& f) { return torch::elementSize(feature_scalar_type(f.type)); }

// LeRobot's codec names in the video info block.
std::string codec_of_encoder(const std::string& encoder) {
  if (encoder == "libsvtav1" || encoder == "libaom-av1" || encoder == "librav1e") return "av1";
  if (encoder == "libx264") return "h264";
  if (encoder == "libx265") return "hevc";
  if (encoder == "libvpx-vp9") return "vp9";
  return encoder;
}

// Hugging Face `datasets` features of the data files, stored as the "huggingface" key of the
// Parquet metadata so that datasets.load_dataset sees LeRobot's types. ref: utils.py
// get_hf_features_from_features.
Json hf_features(const std::vector<FeatureSpec>& columns, const std::vector<std::string>& images) {
  Json features = Json::object();
  for (const auto& f : columns) {
    const auto layout = column_layout(f);
    const Json value = {{"dtype", feature_type_name(f.type)}, {"_type", "Value"}};
    features[f.key] = layout.list ? Json{{"feature", value}, {"length", layout.width}, {"_type", "Sequence"}} : value;
  }
  for (const auto& key : images) features[key] = Json{{"_type", "Image"}};
  return Json{{"info", {{"features", features}}}};
}

// One parquet row per frame of `frames` [T, H, W, 3] uint8: the PNG bytes, and a null path
// (datasets' Image with embedded bytes).
std::array<parquet::Column, 2> png_columns(const torch::Tensor& frames) {
  const int64_t n = frames.size(0), height = frames.size(1), width = frames.size(2);
  const auto frame_bytes = static_cast<size_t>(height * width * 3);
  std::vector<std::string> png(static_cast<size_t>(n));
  const auto* data = frames.data_ptr<uint8_t>();
  for (int64_t i = 0; i < n; ++i)
    png[static_cast<size_t>(i)] =
        png::encode({data + static_cast<size_t>(i) * frame_bytes, frame_bytes}, width, height);
  parquet::Column bytes, path;
  bytes.values = std::move(png);
  bytes.num_rows = path.num_rows = n;
  path.values = std::vector<std::string>(static_cast<size_t>(n));
  path.validity.assign(static_cast<size_t>(n), 0);
  return {std::move(bytes), std::move(path)};
}

}  // namespace

// Marks <out>.partial as this writer's, so that a rerun may remove it.
constexpr char kPartialMarker[] = ".fibertune-partial";

class LeRobotWriter::Impl {
 public:
  Impl(fs::path dir, std::vector<FeatureSpec> features, LeRobotWriterOptions options)
      : dir_(std::move(dir)), options_(std::move(options)) {
    check(!dir_.empty(), "LeRobot writer: empty dataset path");
    if (dir_.filename().empty()) dir_ = dir_.parent_path();  // "out/" -> "out"
    partial_ = dir_;
    partial_ += ".partial";
    check(!fs::exists(dir_), dir_.string(), ": already exists; the writer creates a new dataset");
    check(options_.fps > 0 && std::isfinite(options_.fps), "LeRobot writer: fps must be positive, got ", options_.fps);
    check(options_.chunks_size > 0, "LeRobot writer: chunks_size must be positive");
    check(options_.data_files_size_in_mb > 0 && options_.video_files_size_in_mb > 0,
          "LeRobot writer: data_files_size_in_mb and video_files_size_in_mb must be positive");
    std::set<std::string> keys;
    for (const auto& d : default_frame_features()) keys.insert(d.key);
    for (auto& f : features) {
      check(!f.key.empty(), "LeRobot writer: a feature has an empty key");
      check(keys.insert(f.key).second, "LeRobot writer: feature '", f.key,
            "' is declared twice or is a default column");
      if (f.is_visual()) {
        check(f.shape.size() == 3 && f.shape[2] == 3 && f.shape[0] > 0 && f.shape[1] > 0, "LeRobot writer: camera '",
              f.key, "' must have shape [H, W, 3]");
        if (f.names.empty()) f.names = {"height", "width", "channels"};
      }
      if (f.type == FeatureType::kImage) {
        images_.push_back(f.key);  // PNG in the data files
      } else if (f.type == FeatureType::kVideo) {
        check(f.shape[0] % 2 == 0 && f.shape[1] % 2 == 0, "LeRobot writer: camera '", f.key, "' is ", f.shape[1], "x",
              f.shape[0], "; yuv420p video needs an even width and height");
        check(options_.video.encoder != "libsvtav1" || (f.shape[0] >= 64 && f.shape[1] >= 64),
              "LeRobot writer: camera '", f.key, "' is ", f.shape[1], "x", f.shape[0],
              "; SVT-AV1 encodes 64x64 and larger (choose another encoder, e.g. libx264, for smaller frames)");
        check(std::floor(options_.fps) == options_.fps, "LeRobot writer: camera '", f.key,
              "' needs an integer fps for its video stream, got ", options_.fps);
        // The key names the camera's video folder: one file name, never a path.
        check_path_component(f.key, "LeRobot writer: camera");
        cameras_.push_back(f.key);
      } else {
        column_layout(f);  // throws for what cannot be stored
        numeric_.push_back(f.key);
      }
      features_.push_back(f);
    }
    columns_ = features_;
    columns_.erase(std::remove_if(columns_.begin(), columns_.end(), [](const FeatureSpec& f) { return f.is_visual(); }),
                   columns_.end());
    for (auto& d : default_frame_features()) columns_.push_back(d);
    for (const auto& c : columns_) {
      const auto layout = column_layout(c);
      if (layout.list)
        schema_.list(c.key, layout.type);
      else
        schema_.column(c.key, layout.type);
      row_bytes_ += static_cast<double>(layout.width) * static_cast<double>(element_size(c));
    }
    for (const auto& key : images_) schema_.image(key);
    try {
      // Only a folder this writer made (its marker inside) is removed; anything else there is
      // somebody's data.
      if (fs::exists(fs::symlink_status(partial_))) {
        check(fs::is_directory(fs::symlink_status(partial_)) && fs::exists(partial_ / kPartialMarker),
              partial_.string(), ": exists and is not an unfinished dataset of this writer; move it away");
        log_warn(partial_.string(), ": removing the unfinished dataset left there");
        fs::remove_all(partial_);
      }
      fs::create_directories(partial_ / "meta");
      std::ofstream(partial_ / kPartialMarker) << "an unfinished dataset of fibertune's LeRobot writer\n";
    } catch (const fs::filesystem_error& e) {
      fail(partial_.string(), ": cannot create the dataset folder (", e.what(), ")");
    }
  }

  ~Impl() {
    if (finished_) return;
    // Writers first: each removes its own temporary file.
    data_.writer.reset();
    videos_.clear();
    std::error_code ec;
    fs::remove_all(partial_, ec);
  }

  void add_episode(const Episode& episode) {
    check(!finished_, dir_.string(), ": add_episode after finish()");
    check(!broken_, dir_.string(), ": the writer stopped after a failed write; start the dataset again");
    const int64_t ep = static_cast<int64_t>(episodes_.size());
    const std::string where = dir_.string() + ": episode " + std::to_string(ep);
    int64_t length = 0;
    try {
      length = episode.length();
    } catch (const Error& e) {
      fail(where, ": ", e.what());
    }
    check(!episode.task.empty(), where, ": empty task");
    // Every declared key present with the declared dtype and per-frame shape; nothing else.
    std::map<std::string, torch::Tensor> numeric;
    for (const auto& f : features_) {
      if (f.is_visual()) continue;
      const auto it = episode.features.find(f.key);
      check(it != episode.features.end(), where, ": feature '", f.key, "' is missing");
      const auto& t = it->second;
      check(t.scalar_type() == feature_scalar_type(f.type), where, ": feature '", f.key, "' is ", t.scalar_type(),
            " but is declared ", feature_type_name(f.type));
      std::vector<int64_t> want = {length};
      want.insert(want.end(), f.shape.begin(), f.shape.end());
      const bool scalar_ok = (f.shape.empty() || f.shape == std::vector<int64_t>{1}) && t.dim() == 1;
      check(t.sizes().vec() == want || scalar_ok, where, ": feature '", f.key, "' has shape ", t.sizes(), ", expected ",
            torch::IntArrayRef(want));
      numeric[f.key] = t.reshape(want).contiguous();
    }
    for (const auto& [key, _] : episode.features)
      check(std::find(numeric_.begin(), numeric_.end(), key) != numeric_.end(), where, ": feature '", key,
            "' is not declared",
            find(key) != nullptr ? " as a feature (it is a camera; put it in Episode::cameras)" : "");
    std::map<std::string, torch::Tensor> cameras;
    for (const auto& f : features_) {
      if (!f.is_visual()) continue;
      const std::string& key = f.key;
      const auto it = episode.cameras.find(key);
      check(it != episode.cameras.end(), where, ": camera '", key, "' is missing");
      const auto& t = it->second;
      check(t.scalar_type() == torch::kByte, where, ": camera '", key, "' is ", t.scalar_type(), ", expected uint8");
      check(t.dim() == 4 && t.size(1) == f.shape[0] && t.size(2) == f.shape[1] && t.size(3) == 3, where, ": camera '",
            key, "' has shape ", t.sizes(), ", expected [", length, ", ", f.shape[0], ", ", f.shape[1], ", 3]");
      cameras[key] = t.contiguous();
    }
    for (const auto& [key, _] : episode.cameras)
      check(cameras.count(key), where, ": camera '", key, "' is not declared");

    // Default columns. ref: lerobot_dataset.py add_frame / save_episode.
    const auto frame_index = torch::arange(length, torch::kLong);
    const int64_t task = task_index(episode.task);
    numeric["timestamp"] = (frame_index.to(torch::kDouble) / options_.fps).to(torch::kFloat);
    numeric["frame_index"] = frame_index;
    numeric["episode_index"] = torch::full({length}, ep, torch::kLong);
    numeric["index"] = frame_index + frames_;
    numeric["task_index"] = torch::full({length}, task, torch::kLong);
    EpisodeRecord record;
    record.episode_index = ep;
    record.length = length;
    record.tasks = {episode.task};
    record.from = frames_;
    record.to = frames_ + length;
    record.stats = episode_stats(numeric, cameras);

    try {
      write_data(numeric, cameras, length, record);
      for (const auto& key : cameras_) write_video(key, cameras.at(key), length, record);
    } catch (const fs::filesystem_error& e) {
      broken_ = true;
      fail(where, ": cannot write (", e.what(), ")");
    } catch (...) {
      broken_ = true;
      throw;
    }
    if (task == static_cast<int64_t>(tasks_.size())) tasks_.push_back(episode.task);
    frames_ += length;
    episodes_.push_back(std::move(record));
  }

  void finish() {
    check(!finished_, dir_.string(), ": finish() called twice");
    check(!broken_, dir_.string(), ": the writer stopped after a failed write; start the dataset again");
    check(!episodes_.empty(), dir_.string(), ": no episodes were added");
    try {
      if (data_.writer) data_.writer->close();
      data_.writer.reset();
      std::map<std::string, std::string> codecs;
      for (auto& [key, v] : videos_) {
        codecs[key] = codec_of_encoder(v.writer->encoder());
        v.writer->close();
      }
      videos_.clear();

      write_tasks_parquet(partial_ / "meta" / "tasks.parquet", tasks_);
      std::vector<std::string> stat_features;
      for (const auto& f : features_) stat_features.push_back(f.key);
      for (const auto& d : default_frame_features()) stat_features.push_back(d.key);
      write_episodes_parquet(partial_ / "meta" / "episodes" / "chunk-000" / "file-000.parquet", episodes_, cameras_,
                             stat_features);
      StatsTable stats;
      for (const auto& key : stat_features) {
        std::vector<FeatureStats> parts;
        for (const auto& e : episodes_) parts.push_back(e.stats.at(key));
        stats[key] = aggregate_stats(parts);
      }
      write_stats_json(partial_ / "meta" / "stats.json", stats);

      LeRobotInfo info;
      info.version = LeRobotVersion::kV30;
      info.robot_type = options_.robot_type;
      info.fps = options_.fps;
      info.total_episodes = static_cast<int64_t>(episodes_.size());
      info.total_frames = frames_;
      info.total_tasks = static_cast<int64_t>(tasks_.size());
      info.chunks_size = options_.chunks_size;
      info.data_files_size_in_mb = options_.data_files_size_in_mb;
      info.video_files_size_in_mb = options_.video_files_size_in_mb;
      info.data_path = kV30DataPath;
      info.video_path = cameras_.empty() ? "" : kV30VideoPath;
      info.features = features_;
      for (auto& f : info.features) {
        if (f.type != FeatureType::kVideo) continue;
        // ref: video_utils.py get_video_info: the stream's own description.
        f.info = Json{{"video.height", f.shape[0]},
                      {"video.width", f.shape[1]},
                      {"video.codec", codecs.count(f.key) ? codecs[f.key] : "av1"},
                      {"video.pix_fmt", "yuv420p"},
                      {"video.is_depth_map", false},
                      {"video.fps", static_cast<int64_t>(options_.fps)},
                      {"video.channels", 3},
                      {"video.g", options_.video.gop},
                      {"has_audio", false}};
        if (options_.video.crf) f.info["video.crf"] = *options_.video.crf;
      }
      for (const auto& d : default_frame_features()) info.features.push_back(d);
      info.extra = Json{{"splits", {{"train", "0:" + std::to_string(episodes_.size())}}}};
      write_lerobot_info(partial_ / "meta" / "info.json", info);

      check(!fs::exists(dir_), dir_.string(), ": appeared while the dataset was being written");
      fs::remove(partial_ / kPartialMarker);
      fs::rename(partial_, dir_);
    } catch (const fs::filesystem_error& e) {
      broken_ = true;
      fail(dir_.string(), ": cannot finish the dataset (", e.what(), ")");
    } catch (...) {
      broken_ = true;
      throw;
    }
    finished_ = true;
  }

  int64_t episodes_written() const { return static_cast<int64_t>(episodes_.size()); }
  int64_t frames_written() const { return frames_; }

 private:
  struct DataFile {
    std::unique_ptr<parquet::Writer> writer;
    int64_t chunk = 0, file = 0, frames = 0;
    double bytes = 0;
  };
  struct VideoFile {
    std::unique_ptr<video::Writer> writer;
    fs::path target;
    int64_t chunk = 0, file = 0, frames = 0;
  };

  const FeatureSpec* find(const std::string& key) const {
    for (const auto& f : features_)
      if (f.key == key) return &f;
    return nullptr;
  }

  int64_t task_index(const std::string& task) const {
    const auto it = std::find(tasks_.begin(), tasks_.end(), task);
    return static_cast<int64_t>(it - tasks_.begin());
  }

  // ref: utils.py update_chunk_file_indices.
  void next_file(int64_t& chunk, int64_t& file) const {
    if (file == options_.chunks_size - 1) {
      file = 0;
      ++chunk;
    } else {
      ++file;
    }
  }

  void write_data(const std::map<std::string, torch::Tensor>& numeric,
                  const std::map<std::string, torch::Tensor>& cameras, int64_t length, EpisodeRecord& record) {
    std::vector<parquet::Column> columns;
    for (const auto& c : columns_) columns.push_back(column_from_tensor(numeric.at(c.key), c));
    // Roll before the episode would carry the file past its size (LeRobot's test in
    // _save_episode_data). The size is the uncompressed column bytes and the PNG bytes: Parquet
    // compresses these small numeric rows little, and the estimate is the same on every machine.
    double episode_bytes = row_bytes_ * static_cast<double>(length);
    for (const auto& key : images_)
      for (auto& column : png_columns(cameras.at(key))) {
        for (const auto& png : column.get<std::string>()) episode_bytes += static_cast<double>(png.size());
        columns.push_back(std::move(column));
      }
    if (data_.writer && data_.frames > 0 &&
        (data_.bytes + episode_bytes) / kBytesPerMb >= options_.data_files_size_in_mb) {
      data_.writer->close();
      data_.writer.reset();
      next_file(data_.chunk, data_.file);
      data_.frames = 0;
      data_.bytes = 0;
    }
    if (!data_.writer) {
      const auto path =
          partial_ / format_path_template(kV30DataPath, {{"chunk_index", data_.chunk}, {"file_index", data_.file}});
      fs::create_directories(path.parent_path());
      parquet::WriterOptions options;
      options.key_value_metadata.push_back({"huggingface", hf_features(columns_, images_).dump()});
      data_.writer = std::make_unique<parquet::Writer>(path, schema_, options);
    }
    data_.writer->write_row_group(columns);  // one row group per episode
    record.data_chunk = data_.chunk;
    record.data_file = data_.file;
    data_.frames += length;
    data_.bytes += episode_bytes;
  }

  void write_video(const std::string& key, const torch::Tensor& frames, int64_t length, EpisodeRecord& record) {
    auto& v = videos_[key];
    if (v.writer && v.frames > 0) {
      // ref: _save_episode_video: a new file once this episode would take the file past the
      // limit; the episode's size is predicted from the file's bytes per frame so far.
      const double size = static_cast<double>(v.writer->bytes_written()) / kBytesPerMb;
      const double predicted = size / static_cast<double>(v.frames) * static_cast<double>(length);
      if (size + predicted >= options_.video_files_size_in_mb) {
        v.writer->close();
        v.writer.reset();
        next_file(v.chunk, v.file);
        v.frames = 0;
      }
    }
    if (!v.writer) {
      v.target = partial_ / format_path_template(kV30VideoPath, {{"chunk_index", v.chunk}, {"file_index", v.file}},
                                                 {{"video_key", key}});
      fs::create_directories(v.target.parent_path());
      auto options = options_.video;
      options.fps = static_cast<int>(options_.fps);
      v.writer = std::make_unique<video::Writer>(v.target, static_cast<int>(frames.size(2)),
                                                 static_cast<int>(frames.size(1)), options);
    }
    const auto frame_bytes = static_cast<size_t>(frames.size(1) * frames.size(2) * 3);
    const auto* data = frames.data_ptr<uint8_t>();
    for (int64_t i = 0; i < length; ++i) v.writer->write({data + static_cast<size_t>(i) * frame_bytes, frame_bytes});
    // Episodes follow one another in the stream; frame i of the file is at i / fps.
    EpisodeRecord::Video out;
    out.chunk = v.chunk;
    out.file = v.file;
    out.from_timestamp = static_cast<double>(v.frames) / options_.fps;
    out.to_timestamp = static_cast<double>(v.frames + length) / options_.fps;
    record.videos[key] = out;
    v.frames += length;
  }

  fs::path dir_, partial_;
  LeRobotWriterOptions options_;
  std::vector<FeatureSpec> features_;  // as declared, info.json order
  std::vector<FeatureSpec> columns_;   // the data file columns: numeric features + defaults
  std::vector<std::string> numeric_;
  std::vector<std::string> cameras_;  // video features
  std::vector<std::string> images_;   // image features (PNG in the data files)
  parquet::SchemaBuilder schema_;
  double row_bytes_ = 0;
  std::vector<std::string> tasks_;
  std::vector<EpisodeRecord> episodes_;
  DataFile data_;
  std::map<std::string, VideoFile> videos_;
  int64_t frames_ = 0;
  bool broken_ = false;
  bool finished_ = false;
};

LeRobotWriter::LeRobotWriter(fs::path dir, std::vector<FeatureSpec> features, LeRobotWriterOptions options)
    : impl_(std::make_unique<Impl>(std::move(dir), std::move(features), std::move(options))) {}
LeRobotWriter::~LeRobotWriter() = default;
LeRobotWriter::LeRobotWriter(LeRobotWriter&&) noexcept = default;
LeRobotWriter& LeRobotWriter::operator=(LeRobotWriter&&) noexcept = default;

void LeRobotWriter::add_episode(const Episode& episode) {
  check(impl_ != nullptr, "LeRobot writer: used after move");
  impl_->add_episode(episode);
}

void LeRobotWriter::finish() {
  check(impl_ != nullptr, "LeRobot writer: used after move");
  impl_->finish();
}

int64_t LeRobotWriter::episodes_written() const { return impl_ ? impl_->episodes_written() : 0; }
int64_t LeRobotWriter::frames_written() const { return impl_ ? impl_->frames_written() : 0; }

}  // namespace fibertune
