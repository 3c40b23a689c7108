#include "data/lerobot/verify.h"

#include <cmath>
#include <set>

#include "core/error.h"
#include "data/lerobot/columns.h"
#include "data/lerobot/episode_stats.h"
#include "io/video/decoder.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;

// ref: lerobot datasets/utils.py check_timestamps_sync, tolerance_s = 1e-4.
constexpr double kToleranceS = 1e-4;

class Problems {
 public:
  Problems(VerifyReport& report, size_t max) : report_(report), max_(max) {}
  ~Problems() {
    if (dropped_ > 0) report_.problems.push_back("... and " + std::to_string(dropped_) + " more problems");
  }
  template <typename... Args>
  void add(Args&&... args) {
    if (report_.problems.size() < max_)
      report_.problems.push_back(detail::concat(std::forward<Args>(args)...));
    else
      ++dropped_;
  }

 private:
  VerifyReport& report_;
  size_t max_;
  int64_t dropped_ = 0;
};

std::vector<std::string> numeric_keys(const LeRobotInfo& info) {
  std::vector<std::string> out;
  for (const auto& f : info.features)
    if (is_numeric_feature(f)) out.push_back(f.key);
  for (const auto& d : default_frame_features())
    if (!info.find(d.key)) out.push_back(d.key);
  return out;
}

void check_stats(const LeRobotDataset& ds, Problems& problems) {
  const auto& info = ds.info();
  const auto root = ds.root();
  if (ds.stats().empty()) {
    problems.add(root.string(), ": meta/stats.json is missing",
                 info.version == LeRobotVersion::kV21 ? " (and so is meta/episodes_stats.jsonl)" : "",
                 "; `fibertune dataset stats` recomputes it");
    return;
  }
  // v2.1 files carry no quantiles; v3.0 ones do.
  std::vector<std::string> wanted = {"min", "max", "mean", "std", "count"};
  if (info.version == LeRobotVersion::kV30)
    for (const char* q : {"q01", "q10", "q50", "q90", "q99"}) wanted.push_back(q);
  for (const auto& f : info.features) {
    if (!is_numeric_feature(f) && !f.is_visual()) continue;
    const auto it = ds.stats().find(f.key);
    if (it == ds.stats().end()) {
      problems.add(root.string(), ": meta/stats.json has no statistics for '", f.key, "'");
      continue;
    }
    const int64_t width = f.is_visual() ? f.shape[2] : (f.shape.empty() ? 1 : f.shape[0]);
    for (const auto& name : wanted) {
      const auto& t = stat_by_name(it->second, name);
      if (!t.defined())
        problems.add(root.string(), ": meta/stats.json: '", f.key, "' lacks '", name, "'");
      else if (name != "count" && t.numel() != width)
        problems.add(root.string(), ": meta/stats.json: '", f.key, "' ", name, " has ", t.numel(), " values, expected ",
                     width);
    }
  }
}

void check_videos(const LeRobotDataset& ds, VerifyReport& report, Problems& problems) {
  const auto& info = ds.info();
  const auto root = ds.root();
  const auto ts = ds.column("timestamp").reshape({-1}).to(torch::kDouble).contiguous();
  const auto* t = ts.data_ptr<double>();
  for (const auto& key : ds.camera_keys()) {
    const auto* f = info.find(key);
    if (f->type != FeatureType::kVideo) continue;
    // Episodes by video file, in stream order.
    std::map<fs::path, std::vector<const LeRobotEpisode*>> by_file;
    for (int64_t k = 0; k < ds.num_episodes(); ++k) {
      const auto& e = ds.episode(ds.episodes()[static_cast<size_t>(k)].episode_index);
      by_file[e.videos.at(key).file].push_back(&e);
    }
    for (auto& [file, episodes] : by_file) {
      ++report.video_files;
      const std::string name = file.lexically_relative(root).string();
      std::sort(episodes.begin(), episodes.end(), [&](const auto* a, const auto* b) {
        return a->videos.at(key).from_timestamp < b->videos.at(key).from_timestamp;
      });
      try {
        video::Decoder decoder(file, {.threads = 1});
        const auto& s = decoder.info();
        if (s.width != f->shape[1] || s.height != f->shape[0])
          problems.add(name, ": the stream is ", s.width, "x", s.height, " but info.json declares ", f->shape[1], "x",
                       f->shape[0]);
        if (s.fps > 0 && std::abs(s.fps - info.fps) > 1e-3)
          problems.add(name, ": the stream runs at ", s.fps, " fps but info.json says ", info.fps);
        for (const auto* e : episodes) {
          const auto& v = e->videos.at(key);
          const double span = static_cast<double>(e->length) / info.fps;
          if (std::abs(v.to_timestamp - v.from_timestamp - span) > kToleranceS)
            problems.add(name, ": episode ", e->episode_index, " spans from_timestamp ", v.from_timestamp,
                         " to to_timestamp ", v.to_timestamp, " but has ", e->length, " frames (", span, " s)");
          if (s.duration_s > 0 && v.to_timestamp > s.duration_s + kToleranceS)
            problems.add(name, ": episode ", e->episode_index, " ends at to_timestamp ", v.to_timestamp,
                         " past the end of the video (", s.duration_s, " s)");
          std::vector<double> at;
          for (int64_t g = e->from; g < e->to; ++g) at.push_back(v.from_timestamp + t[g]);
          try {
            std::vector<uint8_t> rgb(at.size() * static_cast<size_t>(s.width * s.height * 3));
            decoder.frames_at(at, rgb);
            report.video_frames_decoded += static_cast<int64_t>(at.size());
          } catch (const Error& error) {
            problems.add(name, ": episode ", e->episode_index, ": ", error.what());
            decoder = video::Decoder(file, {.threads = 1});  // its position is unknown after a failure
          }
        }
      } catch (const Error& error) {
        problems.add(name, ": ", error.what());
      }
    }
  }
}

// Every frame of every image feature decodes (LeRobotDataset checks the PNG and its size).
void check_images(const LeRobotDataset& ds, VerifyReport& report, Problems& problems) {
  for (const auto& key : ds.camera_keys()) {
    if (ds.info().find(key)->type != FeatureType::kImage) continue;
    for (int64_t g = 0; g < ds.num_frames(); ++g) {
      try {
        ds.get(g, {}, {key});
        ++report.image_frames_decoded;
      } catch (const Error& error) {
        problems.add(error.what());
      }
    }
  }
}

}  // namespace

VerifyReport verify_lerobot_dataset(const fs::path& root, size_t max_problems) {
  VerifyReport report;
  Problems problems(report, max_problems);
  std::unique_ptr<LeRobotDataset> opened;
  try {
    opened = LeRobotDataset::open(root);
  } catch (const std::exception& e) {
    problems.add(e.what());
    return report;
  }
  const auto& ds = *opened;
  const auto& info = ds.info();
  report.episodes = ds.num_episodes();
  report.frames = ds.num_frames();
  if (info.total_episodes != ds.num_episodes())
    problems.add(root.string(), ": meta/info.json: total_episodes is ", info.total_episodes,
                 " but the episodes table has ", ds.num_episodes());
  if (info.total_frames != ds.num_frames())
    problems.add(root.string(), ": meta/info.json: total_frames is ", info.total_frames, " but the data holds ",
                 ds.num_frames());
  if (info.total_tasks != static_cast<int64_t>(ds.tasks().size()))
    problems.add(root.string(), ": meta/info.json: total_tasks is ", info.total_tasks, " but there are ",
                 ds.tasks().size(), " tasks");

  const auto ts_column = ds.column("timestamp").reshape({-1}).to(torch::kDouble).contiguous();
  const auto fi_column = ds.column("frame_index").reshape({-1}).to(torch::kLong).contiguous();
  const auto ti_column = ds.column("task_index").reshape({-1}).to(torch::kLong).contiguous();
  const auto* ts = ts_column.data_ptr<double>();
  const auto* fi = fi_column.data_ptr<int64_t>();
  const auto* ti = ti_column.data_ptr<int64_t>();
  std::set<fs::path> data_files;
  for (const auto& range : ds.episodes()) {
    const auto& e = ds.episode(range.episode_index);
    data_files.insert(e.data_file);
    const std::string file = e.data_file.lexically_relative(root).string();
    int64_t bad = 0;
    for (int64_t g = e.from; g < e.to; ++g) {
      const double want = static_cast<double>(fi[g]) / info.fps;
      const double got = ts[g];
      if (std::abs(got - want) > kToleranceS && bad++ == 0)
        problems.add(file, ": episode ", e.episode_index, " frame ", g - e.from, " (index ", g, "): timestamp ", got,
                     " differs from frame_index / fps = ", want, " by more than ", kToleranceS, " s");
    }
    if (bad > 1) problems.add(file, ": episode ", e.episode_index, ": ", bad - 1, " more frames with such timestamps");
    std::set<int64_t> task_indices;
    for (int64_t g = e.from; g < e.to; ++g) task_indices.insert(ti[g]);
    for (const int64_t task : task_indices) {
      const auto& text = ds.tasks()[static_cast<size_t>(task)];
      if (std::find(e.tasks.begin(), e.tasks.end(), text) == e.tasks.end())
        problems.add(root.string(), ": episode ", e.episode_index, ": its frames have task \"", text,
                     "\", which the episodes table does not list for it");
    }
  }
  report.data_files = static_cast<int64_t>(data_files.size());
  check_videos(ds, report, problems);
  check_images(ds, report, problems);
  check_stats(ds, problems);
  return report;
}

StatsTable compute_dataset_stats(const LeRobotDataset& ds) {
  const auto keys = numeric_keys(ds.info());
  std::map<std::string, std::vector<FeatureStats>> parts;
  for (const auto& range : ds.episodes()) {
    std::map<std::string, torch::Tensor> numeric, cameras;
    for (const auto& key : keys) numeric[key] = ds.column(key).slice(0, range.from, range.to);
    const auto picks = image_stats_sample_indices(range.to - range.from);
    for (const auto& key : ds.camera_keys()) {
      // Only the sampled frames: decoding every frame of a long episode would be wasted.
      std::vector<torch::Tensor> frames;
      for (const int64_t i : picks) frames.push_back(ds.get(range.from + i, {}, {key}).cameras.at(key));
      cameras[key] = torch::stack(frames);
    }
    auto table = episode_stats(numeric, {});
    for (const auto& [key, frames] : cameras) table.emplace(key, compute_stats(image_stats_pixels(frames)));
    for (auto& [key, s] : table) parts[key].push_back(std::move(s));
  }
  StatsTable out;
  for (auto& [key, p] : parts) out[key] = aggregate_stats(p);
  return out;
}

}  // namespace fibertune
