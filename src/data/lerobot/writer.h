// Writing a LeRobot v3.0 dataset: meta/info.json, meta/stats.json, meta/tasks.parquet,
// meta/episodes/chunk-XXX/file-YYY.parquet, data/chunk-XXX/file-YYY.parquet and one video
// stream per `video` camera in videos/<key>/chunk-XXX/file-YYY.mp4, many episodes per file.
// `image` cameras are PNG frames in the data files instead (a struct {bytes, path} column,
// as Hugging Face datasets embed images): no video codec is needed to write or read them.
// ref: lerobot datasets/lerobot_dataset.py (v3.0 layout), datasets/utils.py.
//
// The dataset appears atomically: everything is written under `<dir>.partial`, and finish()
// renames that folder to `dir`. An exception, or destroying the writer without finish(),
// removes the partial folder; `dir` never holds a half-written dataset. A `<dir>.partial` left
// by a killed process is removed (with a warning) when a new writer starts there.
//
// Each episode is one row group of the current data file and a run of frames appended to each
// camera's current video (from_timestamp of an episode = the frames before it in that file /
// fps). A new file starts when the episode would take the current one past its size limit:
// for data files the size counted is the uncompressed column bytes plus the PNG bytes
// (deterministic; Parquet barely compresses these rows), for videos the bytes the encoder has written so far plus the
// file's bytes per frame times the episode's frames (LeRobot's prediction).
//
// Statistics: per episode as LeRobot computes them (compute_stats.py; camera frames sampled
// and strided, per channel in [0, 1]), for the declared features and the default columns,
// stored as `stats/<feature>/<stat>` columns of the episodes table and aggregated into
// meta/stats.json. The episodes table holds camera statistics as flat lists of C values where
// LeRobot nests them [C, 1, 1]: our Parquet writer writes one level of LIST.
//
// Not written: `string` features, and non-visual features of more than one dimension.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "data/episode.h"
#include "data/lerobot/info.h"
#include "io/video/writer.h"

namespace fibertune {

struct LeRobotWriterOptions {
  double fps = 30;
  std::string robot_type;
  // Encoder settings of the camera streams (LeRobot's: SVT-AV1, CRF 30, GOP 2, yuv420p).
  video::WriterOptions video;
  // A new data / video file is started once the current one passes this size (v3.0's
  // data_files_size_in_mb / video_files_size_in_mb).
  double data_files_size_in_mb = 100;
  double video_files_size_in_mb = 200;
  int64_t chunks_size = 1000;  // files per chunk folder
};

class LeRobotWriter {
 public:
  // Declares the dataset's features: the non-visual ones (shape [D] or [], dtypes as in
  // LeRobotInfo) and the cameras (type kVideo or kImage, shape [H, W, 3]). The default frame columns
  // (timestamp, frame_index, episode_index, index, task_index) are added by the writer.
  // Throws fibertune::Error if `dir` exists, a feature is malformed or cannot be stored, a key
  // repeats or names a default column, or a camera cannot be encoded (odd sizes for yuv420p,
  // under 64x64 for SVT-AV1, a fractional fps).
  LeRobotWriter(std::filesystem::path dir, std::vector<FeatureSpec> features, LeRobotWriterOptions options = {});
  ~LeRobotWriter();
  LeRobotWriter(LeRobotWriter&&) noexcept;
  LeRobotWriter& operator=(LeRobotWriter&&) noexcept;

  // Appends one episode. Every declared feature and camera must be present with the
  // declared shape per frame and dtype, and nothing else; a mismatch is one error naming the
  // episode and the key, and leaves the dataset as it was before the call. A feature of shape
  // [1] may be given as [T] or [T, 1]. After a failed write (a full disk, an encoder error) the
  // writer refuses further calls, and the partial dataset is removed when it is destroyed.
  void add_episode(const Episode& episode);

  // Writes the metadata (info, per-episode and aggregate stats, tasks, episodes table),
  // closes every file and renames the folder into place.
  void finish();

  int64_t episodes_written() const;
  int64_t frames_written() const;

 private:
  class Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fibertune
