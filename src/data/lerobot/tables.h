// The metadata tables of a LeRobot dataset besides info.json and stats.json: the tasks and the
// episodes, in both codebase versions. v3.0: meta/tasks.parquet (index `task`, column
// `task_index`) and meta/episodes/chunk-XXX/file-YYY.parquet; v2.1: meta/tasks.jsonl,
// meta/episodes.jsonl and meta/episodes_stats.jsonl.
// ref: lerobot datasets/utils.py, dataset_metadata.py, scripts/convert_dataset_v21_to_v30.py.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "data/stats.h"

namespace fibertune {

inline constexpr char kV30DataPath[] = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
inline constexpr char kV30VideoPath[] = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";

// One row of the v3.0 episodes table.
struct EpisodeRecord {
  int64_t episode_index = 0;
  int64_t length = 0;
  int64_t from = 0;  // dataset_from_index
  int64_t to = 0;    // dataset_to_index, one past the last frame
  std::vector<std::string> tasks;
  int64_t data_chunk = 0, data_file = 0;
  struct Video {
    int64_t chunk = 0, file = 0;
    double from_timestamp = 0, to_timestamp = 0;
  };
  std::map<std::string, Video> videos;  // by camera key
  StatsTable stats;                     // per-episode statistics (written; the reader leaves it empty)
};

// meta/tasks.parquet with the pandas metadata that makes `task` the frame's index, as
// LeRobot's pd.read_parquet expects.
void write_tasks_parquet(const std::filesystem::path& path, const std::vector<std::string>& tasks);
// Tasks by task_index. Throws naming the file for a missing column or task_index values that
// are not 0 .. n-1 each once.
std::vector<std::string> read_tasks_parquet(const std::filesystem::path& path);

// One episodes file with LeRobot's columns: episode_index, tasks, length, data/chunk_index,
// data/file_index, dataset_from_index, dataset_to_index, videos/<key>/{chunk_index, file_index,
// from_timestamp, to_timestamp}, stats/<feature>/<stat> (as flat lists: per-channel image
// statistics hold C values where LeRobot nests them [C, 1, 1]), meta/episodes/chunk_index and
// meta/episodes/file_index.
void write_episodes_parquet(const std::filesystem::path& path, const std::vector<EpisodeRecord>& episodes,
                            const std::vector<std::string>& cameras, const std::vector<std::string>& stat_features);
// The rows of one episodes file (stats left out). Throws naming the file, column and row for a
// missing column, a wrong type, or a null.
std::vector<EpisodeRecord> read_episodes_parquet(const std::filesystem::path& path,
                                                 const std::vector<std::string>& cameras);

// v2.1: meta/tasks.jsonl ({"task_index", "task"} per line) -> tasks by index.
std::vector<std::string> read_tasks_jsonl(const std::filesystem::path& path);
// v2.1: meta/episodes.jsonl ({"episode_index", "tasks", "length"} per line), sorted by
// episode_index, with from/to the cumulative frame ranges.
std::vector<EpisodeRecord> read_episodes_jsonl(const std::filesystem::path& path);
// v2.1: meta/episodes_stats.jsonl ({"episode_index", "stats": {feature: {stat: list}}}) ->
// per-episode statistics by episode_index.
std::map<int64_t, StatsTable> read_episodes_stats_jsonl(const std::filesystem::path& path);

}  // namespace fibertune
