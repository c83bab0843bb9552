#include "scene/exr.h"

#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfInputFile.h>
#include <ImfOutputFile.h>
#include <unistd.h>

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>

#include "util/atomic_file.h"

namespace mvhr::scene {

namespace fs = std::filesystem;

const std::vector<float>& FloatImage::channel(const std::string& name, const std::string& source) const {
  auto it = channels.find(name);
  if (it == channels.end()) {
    std::string have;
    for (const auto& [n, v] : channels) have += (have.empty() ? "" : ", ") + n;
    throw std::runtime_error(source + ": no channel '" + name + "' (channels: " + (have.empty() ? "none" : have) + ")");
  }
  return it->second;
}

std::vector<std::string> FloatImage::group(const std::string& prefix) const {
  std::vector<std::string> out;
  for (const auto& [n, v] : channels)
    if (n.compare(0, prefix.size(), prefix) == 0) out.push_back(n);
  return out;
}

FloatImage read_exr(const std::string& path) {
  if (!fs::exists(path)) throw std::runtime_error(path + ": file not found");
  try {
    Imf::InputFile file(path.c_str());
    const Imath::Box2i dw = file.header().dataWindow();
    FloatImage img;
    img.width = dw.max.x - dw.min.x + 1;
    img.height = dw.max.y - dw.min.y + 1;
    if (img.width <= 0 || img.height <= 0) throw std::runtime_error("empty data window");
    Imf::FrameBuffer fb;
    const std::size_t n = std::size_t(img.width) * std::size_t(img.height);
    for (auto it = file.header().channels().begin(); it != file.header().channels().end(); ++it) {
      if (it.channel().xSampling != 1 || it.channel().ySampling != 1)
        throw std::runtime_error("channel '" + std::string(it.name()) + "' is subsampled (" +
                                 std::to_string(it.channel().xSampling) + "x" + std::to_string(it.channel().ySampling) +
                                 "); expected full-resolution channels");
      if (it.channel().type == Imf::UINT) img.integer_channels.insert(it.name());
      std::vector<float>& v = img.channels[it.name()];
      v.assign(n, 0.f);
      // Slice origin shifted so that (dw.min.x, dw.min.y) maps to v[0].
      char* base = reinterpret_cast<char*>(v.data()) -
                   (std::ptrdiff_t(dw.min.x) + std::ptrdiff_t(dw.min.y) * img.width) * std::ptrdiff_t(sizeof(float));
      fb.insert(it.name(), Imf::Slice(Imf::FLOAT, base, sizeof(float), sizeof(float) * std::size_t(img.width)));
    }
    file.setFrameBuffer(fb);
    file.readPixels(dw.min.y, dw.max.y);
    return img;
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": cannot read as OpenEXR: " + e.what());
  }
}

void write_exr(const std::string& path, const FloatImage& img) {
  if (img.width <= 0 || img.height <= 0)
    throw std::runtime_error(path + ": image size must be positive, got " + std::to_string(img.width) + "x" +
                             std::to_string(img.height));
  if (img.channels.empty()) throw std::runtime_error(path + ": no channels to write");
  const std::size_t n = std::size_t(img.width) * std::size_t(img.height);
  for (const auto& [name, v] : img.channels)
    if (v.size() != n)
      throw std::runtime_error(path + ": channel '" + name + "' has " + std::to_string(v.size()) +
                               " values, expected " + std::to_string(n) + " (" + std::to_string(img.width) + "x" +
                               std::to_string(img.height) + ")");
  fs::path target(path);
  if (target.has_parent_path()) fs::create_directories(target.parent_path());
  const std::string tmp = path + ".tmp." + std::to_string(::getpid()) + ".exr";
  try {
    Imf::Header header(img.width, img.height);
    header.compression() = Imf::ZIP_COMPRESSION;
    for (const auto& [name, v] : img.channels) header.channels().insert(name, Imf::Channel(Imf::FLOAT));
    Imf::OutputFile file(tmp.c_str(), header);
    Imf::FrameBuffer fb;
    for (const auto& [name, v] : img.channels)
      fb.insert(name, Imf::Slice(Imf::FLOAT, const_cast<char*>(reinterpret_cast<const char*>(v.data())), sizeof(float),
                                 sizeof(float) * std::size_t(img.width)));
    file.setFrameBuffer(fb);
    file.writePixels(img.height);
  } catch (const std::exception& e) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw std::runtime_error(path + ": cannot write OpenEXR: " + e.what());
  }
  std::error_code ec;
  fs::rename(tmp, target, ec);
  if (ec) {
    fs::remove(tmp, ec);
    throw std::runtime_error(path + ": cannot move the written file into place: " + ec.message());
  }
}

void write_png(const std::string& path, const cv::Mat& image) {
  std::vector<unsigned char> buf;
  if (!cv::imencode(".png", image, buf)) throw std::runtime_error(path + ": PNG encoding failed");
  write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(buf.data()), buf.size()));
}

}  // namespace mvhr::scene
