// Multi-channel float EXR I/O (OpenEXR): the backbone maps of a bundle ("Z", "conf", "geo.000", ...) and rendered
// outputs. Channels are kept by name; every channel of a file has the same size.
#pragma once

#include <map>
#include <opencv2/core.hpp>
#include <set>
#include <string>
#include <vector>

namespace mvhr::scene {

struct FloatImage {
  int width = 0, height = 0;
  // name → [height·width] row-major values. std::map keeps the names sorted, as EXR stores them.
  std::map<std::string, std::vector<float>> channels;
  // Names of the channels the file stores as UINT (read_exr converts them; maps of real values must not be).
  std::set<std::string> integer_channels;
  bool has(const std::string& name) const { return channels.count(name) > 0; }
  // The channel's values; std::runtime_error naming `source` and the channel when absent.
  const std::vector<float>& channel(const std::string& name, const std::string& source) const;
  // Names starting with `prefix` (e.g. "geo." gives geo.000, geo.001, ...), sorted.
  std::vector<std::string> group(const std::string& prefix) const;
};

// Reads every channel as float32 (half and uint channels are converted; uint ones are listed in integer_channels).
// Throws std::runtime_error naming the file: unreadable, truncated, or a channel subsampled (x/y sampling ≠ 1).
FloatImage read_exr(const std::string& path);
// Writes float32 channels with ZIP compression, atomically (temporary file + rename). Throws when a channel's size
// is not width·height.
void write_exr(const std::string& path, const FloatImage& image);

// Encodes any 8/16-bit 1-, 3- or 4-channel cv::Mat (OpenCV's BGR / BGRA order) as PNG and writes it atomically.
// Throws std::runtime_error naming the file.
void write_png(const std::string& path, const cv::Mat& image);

}  // namespace mvhr::scene
