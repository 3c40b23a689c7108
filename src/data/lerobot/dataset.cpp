#include "data/lerobot/dataset.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <mutex>
#include <set>
#include <variant>

#include "core/error.h"
#include "core/safe_path.h"
#include "data/lerobot/columns.h"
#include "data/lerobot/tables.h"
#include "io/parquet/reader.h"
#include "io/png.h"
#include "io/video/decoder.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;

// Row `index` of a default column held in memory ([N] or [N, 1]), read in place: get() runs
// per sample, and a tensor op per field would cost more than the read.
double value_at(const torch::Tensor& column, int64_t index) {
  const int64_t at = index * column.stride(0);
  switch (column.scalar_type()) {
    case torch::kLong: return static_cast<double>(column.data_ptr<int64_t>()[at]);
    case torch::kInt: return column.data_ptr<int32_t>()[at];
    case torch::kFloat: return column.data_ptr<float>()[at];
    case torch::kDouble: return column.data_ptr<double>()[at];
    default: fail("LeRobot dataset: column of dtype ", column.scalar_type(), " read as a number");
  }
}

int64_t index_at(const torch::Tensor& column, int64_t index) { return static_cast<int64_t>(value_at(column, index)); }

const char* const kDefaultColumns[] = {"timestamp", "frame_index", "episode_index", "index", "task_index"};

bool is_default_column(const std::string& key) {
  return std::find(std::begin(kDefaultColumns), std::end(kDefaultColumns), key) != std::end(kDefaultColumns);
}

// Decoders of one video file, each used by one thread at a time. get() takes one (or opens a
// new one when all are busy) and gives it back when done; a decoder that threw is dropped, as
// its position in the stream is unknown.
class DecoderPool {
 public:
  explicit DecoderPool(fs::path file) : file_(std::move(file)) {}

  class Lease {
   public:
    Lease(DecoderPool& pool, std::unique_ptr<video::Decoder> decoder) : pool_(pool), decoder_(std::move(decoder)) {}
    ~Lease() = default;
    video::Decoder& operator*() { return *decoder_; }
    video::Decoder* operator->() { return decoder_.get(); }
    void give_back() { pool_.put(std::move(decoder_)); }

   private:
    DecoderPool& pool_;
    std::unique_ptr<video::Decoder> decoder_;
  };

  Lease take() {
    {
      std::lock_guard lock(mutex_);
      if (!idle_.empty()) {
        auto d = std::move(idle_.back());
        idle_.pop_back();
        return Lease(*this, std::move(d));
      }
    }
    // One thread per decoder: the loader's workers already decode in parallel.
    return Lease(*this, std::make_unique<video::Decoder>(file_, video::DecoderOptions{.threads = 1}));
  }

  const fs::path& file() const { return file_; }

 private:
  void put(std::unique_ptr<video::Decoder> d) {
    std::lock_guard lock(mutex_);
    idle_.push_back(std::move(d));
  }

  fs::path file_;
  std::mutex mutex_;
  std::vector<std::unique_ptr<video::Decoder>> idle_;
};

std::string rel(const fs::path& root, const fs::path& p) { return p.lexically_relative(root).string(); }

}  // namespace

class LeRobotDataset::Impl {
 public:
  fs::path root;
  LeRobotInfo info;
  StatsTable stats;
  std::vector<std::string> tasks;
  std::vector<LeRobotEpisode> episodes;                    // sorted by episode_index
  std::vector<EpisodeRange> ranges;                        // the same order
  std::map<int64_t, size_t> position;                      // episode_index -> position in `episodes`
  std::vector<FeatureSpec> columns;                        // numeric features held in memory, defaults included
  std::map<std::string, torch::Tensor> values;             // [N, *shape] by global frame index
  std::vector<std::string> cameras;                        // every visual feature, info.json order
  std::vector<std::string> video_cameras;                  // those stored as video
  std::map<std::string, std::vector<std::string>> images;  // image features: PNG bytes by global frame
  std::map<fs::path, std::unique_ptr<DecoderPool>> pools;  // fixed after open()
  int64_t frames = 0;

  void open(const fs::path& dir) {
    root = dir;
    check(fs::is_directory(root), root.string(), ": not a directory");
    info = read_lerobot_info(root / "meta" / "info.json");
    for (const auto& f : info.features)
      if (f.is_visual()) cameras.push_back(f.key);
    for (const auto* f : info.video_features()) video_cameras.push_back(f->key);
    for (const auto& f : info.features)
      if (is_numeric_feature(f)) columns.push_back(f);
    for (const auto& d : default_frame_features())
      if (!info.find(d.key)) columns.push_back(d);
    for (const auto& f : columns) column_layout(f);  // reject what cannot be read, naming the feature

    std::vector<EpisodeRecord> records;
    if (info.version == LeRobotVersion::kV30) {
      tasks = read_tasks_parquet(root / "meta" / "tasks.parquet");
      const auto dir_episodes = root / "meta" / "episodes";
      check(fs::is_directory(dir_episodes), dir_episodes.string(), ": missing (the episodes table)");
      std::vector<fs::path> files;
      for (const auto& entry : fs::recursive_directory_iterator(dir_episodes))
        if (entry.is_regular_file() && entry.path().extension() == ".parquet") files.push_back(entry.path());
      std::sort(files.begin(), files.end());
      check(!files.empty(), dir_episodes.string(), ": no episodes files");
      for (const auto& file : files) {
        auto part = read_episodes_parquet(file, video_cameras);
        records.insert(records.end(), part.begin(), part.end());
      }
    } else {
      tasks = read_tasks_jsonl(root / "meta" / "tasks.jsonl");
      records = read_episodes_jsonl(root / "meta" / "episodes.jsonl");
      for (auto& r : records) {
        const double duration = static_cast<double>(r.length) / info.fps;
        for (const auto& key : video_cameras) r.videos[key] = {0, 0, 0.0, duration};  // one file per episode
      }
    }
    std::sort(records.begin(), records.end(),
              [](const auto& a, const auto& b) { return a.episode_index < b.episode_index; });
    check(!records.empty(), root.string(), ": the dataset has no episodes");
    for (const auto& r : records) {
      LeRobotEpisode e;
      e.episode_index = r.episode_index;
      e.length = r.length;
      e.from = r.from;
      e.to = r.to;
      e.tasks = r.tasks;
      // The templates come from info.json: the files they name must lie inside the dataset.
      const std::string episode = root.string() + ": episode " + std::to_string(r.episode_index);
      e.data_file = resolve_under(root, data_path(r), episode + " data file");
      for (const auto& key : video_cameras) {
        const auto& v = r.videos.at(key);
        e.videos[key] = {resolve_under(root, video_path(r, key), episode + " video '" + key + "'"), v.from_timestamp,
                         v.to_timestamp};
      }
      check(position.emplace(e.episode_index, episodes.size()).second, root.string(), ": episode ", e.episode_index,
            " appears twice in the episodes table");
      episodes.push_back(std::move(e));
    }
    load_data();
    check_episodes();
    for (const auto& e : episodes)
      for (const auto& [key, v] : e.videos) {
        if (pools.count(v.file)) continue;
        check(fs::exists(v.file), root.string(), ": video file ", rel(root, v.file), " is missing (camera '", key,
              "', episode ", e.episode_index, ")");
        pools.emplace(v.file, std::make_unique<DecoderPool>(v.file));
      }
    if (fs::exists(root / "meta" / "stats.json")) {
      stats = read_stats_json(root / "meta" / "stats.json");
    } else if (info.version == LeRobotVersion::kV21 && fs::exists(root / "meta" / "episodes_stats.jsonl")) {
      // ref: v2.1 dataset_metadata.py: global stats are aggregated from episodes_stats.
      std::map<std::string, std::vector<FeatureStats>> parts;
      for (auto& [_, table] : read_episodes_stats_jsonl(root / "meta" / "episodes_stats.jsonl"))
        for (auto& [key, s] : table) parts[key].push_back(std::move(s));
      for (auto& [key, p] : parts) stats[key] = aggregate_stats(p);
    }
  }

  std::string data_path(const EpisodeRecord& r) const {
    if (info.version == LeRobotVersion::kV30)
      return format_path_template(info.data_path, {{"chunk_index", r.data_chunk}, {"file_index", r.data_file}});
    return format_path_template(
        info.data_path, {{"episode_chunk", r.episode_index / info.chunks_size}, {"episode_index", r.episode_index}});
  }

  std::string video_path(const EpisodeRecord& r, const std::string& key) const {
    if (info.version == LeRobotVersion::kV30) {
      const auto& v = r.videos.at(key);
      return format_path_template(info.video_path, {{"chunk_index", v.chunk}, {"file_index", v.file}},
                                  {{"video_key", key}});
    }
    return format_path_template(
        info.video_path, {{"episode_chunk", r.episode_index / info.chunks_size}, {"episode_index", r.episode_index}},
        {{"video_key", key}});
  }

  // Reads every numeric column of every data file the episodes name and places each row at
  // its global `index`.
  void load_data() {
    std::vector<fs::path> files;
    for (const auto& e : episodes)
      if (std::find(files.begin(), files.end(), e.data_file) == files.end()) files.push_back(e.data_file);
    std::sort(files.begin(), files.end());
    std::map<std::string, std::vector<torch::Tensor>> parts;
    std::vector<std::pair<size_t, int64_t>> rows;  // per file: (file, rows)
    for (size_t i = 0; i < files.size(); ++i) {
      const auto& file = files[i];
      const std::string name = rel(root, file);
      check(fs::exists(file), root.string(), ": data file ", name, " is missing");
      const auto reader = parquet::Reader::open(file);
      for (const auto& f : columns) {
        check(reader.has_column(f.key), file.string(), ": missing column '", f.key, "' declared in info.json");
        const auto& d = reader.column(f.key);
        check_column_schema(d, f, file.string());
        parts[f.key].push_back(tensor_from_column(reader.read_column(f.key), d, f, file.string()));
      }
      for (const auto& key : cameras)
        if (info.find(key)->type == FeatureType::kImage) append_image_column(reader, key, images[key]);
      rows.emplace_back(i, reader.num_rows());
    }
    for (auto& [key, p] : parts) values[key] = torch::cat(p, 0);
    frames = values.at("index").size(0);
    for (const auto& [key, column] : images)
      check(static_cast<int64_t>(column.size()) == frames, root.string(), ": image feature '", key, "' has ",
            column.size(), " rows in the data files, the other columns ", frames);
    // Rows may come in any file order; `index` says where each belongs.
    const auto index = values.at("index").reshape({frames});
    const auto* idx = index.data_ptr<int64_t>();
    // Where each index was first seen: (file, row), to name both rows of a repeated index.
    std::vector<std::pair<int32_t, int64_t>> seen(static_cast<size_t>(frames), {-1, 0});
    size_t file = 0;
    int64_t file_row = 0;
    for (int64_t r = 0; r < frames; ++r, ++file_row) {
      while (file_row >= rows[file].second) {
        ++file;
        file_row = 0;
      }
      check(idx[r] >= 0 && idx[r] < frames, files[file].string(), ": row ", file_row, ": index ", idx[r],
            " is out of range (the data files hold ", frames, " frames)");
      auto& first = seen[static_cast<size_t>(idx[r])];
      if (first.first >= 0)
        fail(files[file].string(), ": row ", file_row, ": index ", idx[r], " is repeated (first at row ", first.second,
             first.first == static_cast<int32_t>(file) ? "" : " of " + files[static_cast<size_t>(first.first)].string(),
             ")");
      first = {static_cast<int32_t>(file), file_row};
    }
    const auto order = torch::argsort(index);
    bool sorted = true;
    for (int64_t r = 0; r < frames && sorted; ++r) sorted = idx[r] == r;
    if (!sorted) {
      for (auto& [_, t] : values) t = t.index_select(0, order).contiguous();
      const auto* o = order.data_ptr<int64_t>();
      for (auto& [_, column] : images) {
        std::vector<std::string> by_index(column.size());
        for (int64_t r = 0; r < frames; ++r)
          by_index[static_cast<size_t>(r)] = std::move(column[static_cast<size_t>(o[r])]);
        column = std::move(by_index);
      }
    }
    row_files_ = files;
  }

  // The PNG bytes of image feature `key` (its "<key>.bytes" struct field), appended row by row.
  void append_image_column(const parquet::Reader& reader, const std::string& key, std::vector<std::string>& out) const {
    const std::string path = key + ".bytes";
    check(reader.has_column(path), reader.name(), ": missing column '", path, "' of image feature '", key, "'");
    const auto column = reader.read_column(path);
    const auto* png = std::get_if<std::vector<std::string>>(&column.values);
    check(png != nullptr && column.offsets.empty(), reader.name(), ": column '", path, "' is not binary");
    for (int64_t r = 0; r < column.num_rows; ++r)
      check(!column.is_null(r), reader.name(), ": row ", r, " of image feature '", key,
            "' has no embedded bytes (images stored as paths are not read)");
    out.insert(out.end(), png->begin(), png->end());
  }

  // The episodes table against the data: ranges inside the data, lengths, episode and frame
  // indices of every row, task indices.
  void check_episodes() {
    const auto episode_index = values.at("episode_index").reshape({frames});
    const auto frame_index = values.at("frame_index").reshape({frames});
    const auto task_index = values.at("task_index").reshape({frames});
    const auto* ep = episode_index.data_ptr<int64_t>();
    const auto* fi = frame_index.data_ptr<int64_t>();
    const auto* ti = task_index.data_ptr<int64_t>();
    for (const auto& e : episodes) {
      const std::string where = root.string() + ": episode " + std::to_string(e.episode_index);
      check(e.from >= 0 && e.from < e.to && e.to <= frames, where, ": dataset_from_index ", e.from,
            " / dataset_to_index ", e.to, " point outside the data (", frames, " frames)");
      check(e.to - e.from == e.length, where, ": length ", e.length, " but dataset_from_index ", e.from,
            " / dataset_to_index ", e.to, " span ", e.to - e.from, " frames");
      for (int64_t g = e.from; g < e.to; ++g) {
        check(ep[g] == e.episode_index, where, ": frame ", g, " of ", rel(root, e.data_file), " has episode_index ",
              ep[g]);
        check(fi[g] == g - e.from, where, ": frame ", g, " of ", rel(root, e.data_file), " has frame_index ", fi[g],
              ", expected ", g - e.from);
        check(ti[g] >= 0 && ti[g] < static_cast<int64_t>(tasks.size()), where, ": frame ", g, " has task_index ", ti[g],
              " but there are ", tasks.size(), " tasks");
      }
      ranges.push_back({e.episode_index, e.from, e.to});
    }
    std::vector<EpisodeRange> by_from = ranges;
    std::sort(by_from.begin(), by_from.end(), [](const auto& a, const auto& b) { return a.from < b.from; });
    for (size_t i = 1; i < by_from.size(); ++i)
      check(by_from[i].from >= by_from[i - 1].to, root.string(), ": episodes ", by_from[i - 1].episode_index, " and ",
            by_from[i].episode_index, " overlap in the data");
    by_from_ = std::move(by_from);
  }

  const LeRobotEpisode& episode_at(int64_t index) const {
    check(index >= 0 && index < frames, root.string(), ": frame ", index, " is out of range (", frames, " frames)");
    auto it = std::upper_bound(by_from_.begin(), by_from_.end(), index,
                               [](int64_t i, const EpisodeRange& r) { return i < r.from; });
    check(it != by_from_.begin() && index < std::prev(it)->to, root.string(), ": frame ", index,
          " belongs to no episode");
    return episodes[position.at(std::prev(it)->episode_index)];
  }

  const FeatureSpec& camera_feature(const std::string& key) const {
    const auto* f = info.find(key);
    check(f != nullptr && f->is_visual(), root.string(), ": '", key, "' is not a camera (video or image feature)");
    return *f;
  }

  // Decodes `timestamps` (seconds in the episode) of camera `key` of episode `e` into
  // [n, H, W, 3] uint8.
  torch::Tensor decode(const LeRobotEpisode& e, const std::string& key, const std::vector<double>& timestamps,
                       int64_t first_frame) const {
    const auto& f = camera_feature(key);
    if (f.type == FeatureType::kImage) return decode_png(e, f, timestamps);
    const auto& v = e.videos.at(key);
    auto& pool = *pools.at(v.file);
    std::vector<double> at;
    for (double t : timestamps) at.push_back(v.from_timestamp + t);  // ref: _query_videos
    auto out = torch::empty({static_cast<int64_t>(at.size()), f.shape[0], f.shape[1], 3}, torch::kByte);
    try {
      check(fs::exists(v.file), "video file is missing");
      auto decoder = pool.take();
      check(decoder->info().width == f.shape[1] && decoder->info().height == f.shape[0], "the stream is ",
            decoder->info().width, "x", decoder->info().height, " but info.json declares ", f.shape[1], "x",
            f.shape[0]);
      decoder->frames_at(at, {out.data_ptr<uint8_t>(), static_cast<size_t>(out.numel())});
      decoder.give_back();
    } catch (const Error& error) {
      fail(rel(root, v.file), ": camera '", key, "', episode ", e.episode_index, ", frame ", first_frame, ": ",
           error.what());
    }
    return out;
  }

  // Image features: the frame at each timestamp is the one at round(t * fps) of the episode.
  torch::Tensor decode_png(const LeRobotEpisode& e, const FeatureSpec& f, const std::vector<double>& timestamps) const {
    auto out = torch::empty({static_cast<int64_t>(timestamps.size()), f.shape[0], f.shape[1], 3}, torch::kByte);
    const auto frame_bytes = static_cast<size_t>(f.shape[0] * f.shape[1] * 3);
    const auto& column = images.at(f.key);
    for (size_t i = 0; i < timestamps.size(); ++i) {
      const int64_t frame = std::llround(timestamps[i] * info.fps);
      const std::string where = rel(root, e.data_file) + ": camera '" + f.key + "', episode " +
                                std::to_string(e.episode_index) + ", frame " + std::to_string(frame);
      check(frame >= 0 && frame < e.length, where, ": outside the episode (", e.length, " frames)");
      const auto& png = column[static_cast<size_t>(e.from + frame)];
      const auto image = png::decode({reinterpret_cast<const uint8_t*>(png.data()), png.size()}, where);
      check(image.width == f.shape[1] && image.height == f.shape[0], where, ": the image is ", image.width, "x",
            image.height, " but info.json declares ", f.shape[1], "x", f.shape[0]);
      std::memcpy(out.data_ptr<uint8_t>() + i * frame_bytes, image.rgb.data(), frame_bytes);
    }
    return out;
  }

  std::vector<fs::path> row_files_;
  std::vector<EpisodeRange> by_from_;
};

LeRobotDataset::LeRobotDataset() : impl_(std::make_unique<Impl>()) {}
LeRobotDataset::~LeRobotDataset() = default;

std::unique_ptr<LeRobotDataset> LeRobotDataset::open(const fs::path& root) {
  std::unique_ptr<LeRobotDataset> out(new LeRobotDataset());
  out->impl_->open(root);
  return out;
}

const fs::path& LeRobotDataset::root() const { return impl_->root; }
const LeRobotInfo& LeRobotDataset::info() const { return impl_->info; }
const StatsTable& LeRobotDataset::stats() const { return impl_->stats; }
const std::vector<std::string>& LeRobotDataset::tasks() const { return impl_->tasks; }
int64_t LeRobotDataset::num_episodes() const { return static_cast<int64_t>(impl_->episodes.size()); }
int64_t LeRobotDataset::num_frames() const { return impl_->frames; }
const std::vector<EpisodeRange>& LeRobotDataset::episodes() const { return impl_->ranges; }
std::vector<std::string> LeRobotDataset::camera_keys() const { return impl_->cameras; }

const LeRobotEpisode& LeRobotDataset::episode(int64_t episode_index) const {
  const auto it = impl_->position.find(episode_index);
  check(it != impl_->position.end(), impl_->root.string(), ": no episode ", episode_index);
  return impl_->episodes[it->second];
}

const torch::Tensor& LeRobotDataset::column(const std::string& key) const {
  const auto it = impl_->values.find(key);
  check(it != impl_->values.end(), impl_->root.string(), ": no numeric feature '", key, "'");
  return it->second;
}

FrameSample LeRobotDataset::get(int64_t index, const DeltaIndices& deltas,
                                const std::vector<std::string>& cameras) const {
  const auto& m = *impl_;
  const auto& e = m.episode_at(index);
  FrameSample s;
  s.index = index;
  s.episode_index = e.episode_index;
  s.frame_index = index_at(m.values.at("frame_index"), index);
  s.timestamp = value_at(m.values.at("timestamp"), index);
  s.task = m.tasks[static_cast<size_t>(index_at(m.values.at("task_index"), index))];
  for (const auto& [key, offsets] : deltas)
    check(m.values.count(key), m.root.string(), ": delta indices for '", key, "', which is not a numeric feature",
          std::find(m.cameras.begin(), m.cameras.end(), key) != m.cameras.end()
              ? " (delta indices on cameras are not supported)"
              : "");
  for (const auto& f : m.columns) {
    if (is_default_column(f.key) && !deltas.count(f.key)) continue;
    const auto& column = m.values.at(f.key);
    const auto d = deltas.find(f.key);
    if (d == deltas.end()) {
      s.features[f.key] = column[index].clone();
      continue;
    }
    // ref: lerobot_dataset.py _get_query_indices: clamp to the episode, flag what was clamped.
    std::vector<int64_t> rows;
    auto pad = torch::zeros({static_cast<int64_t>(d->second.size())}, torch::kBool);
    for (size_t k = 0; k < d->second.size(); ++k) {
      const int64_t q = index + d->second[k];
      rows.push_back(std::clamp(q, e.from, e.to - 1));
      if (q < e.from || q >= e.to) pad[static_cast<int64_t>(k)] = true;
    }
    s.features[f.key] = column.index_select(0, torch::tensor(rows, torch::kLong));
    s.is_pad[f.key + "_is_pad"] = pad;
  }
  for (const auto& key : cameras) s.cameras[key] = m.decode(e, key, {s.timestamp}, s.frame_index)[0];
  return s;
}

Episode LeRobotDataset::read_episode(int64_t episode_index) const {
  const auto& m = *impl_;
  const auto& e = episode(episode_index);
  Episode out;
  const int64_t first_task = index_at(m.values.at("task_index"), e.from);
  out.task = m.tasks[static_cast<size_t>(first_task)];
  for (const auto& f : m.columns)
    if (!is_default_column(f.key)) out.features[f.key] = m.values.at(f.key).slice(0, e.from, e.to).clone();
  const auto ts = m.values.at("timestamp").slice(0, e.from, e.to).reshape({-1}).to(torch::kDouble).contiguous();
  const std::vector<double> timestamps(ts.data_ptr<double>(), ts.data_ptr<double>() + ts.numel());
  for (const auto& key : m.cameras) out.cameras[key] = m.decode(e, key, timestamps, 0);
  return out;
}

}  // namespace fibertune
