// EXR round trips with named channel groups, and errors naming the file and channel.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "scene/exr.h"

namespace mvhr::scene {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

TEST(Exr, RoundTripKeepsEveryChannelExactly) {
  const fs::path dir = fs::temp_directory_path() / ("mvhr_exr_" + std::to_string(::getpid()));
  FloatImage img;
  img.width = 5;
  img.height = 3;
  for (const char* name : {"Z", "conf", "geo.000", "geo.001", "pose.000"}) {
    auto& v = img.channels[name];
    for (int i = 0; i < 15; ++i) v.push_back(float(i) * 0.37f - float(name[0]) + 1e-7f * float(i * i));
  }
  const std::string path = (dir / "b.exr").string();
  write_exr(path, img);
  const FloatImage back = read_exr(path);
  EXPECT_EQ(back.width, 5);
  EXPECT_EQ(back.height, 3);
  EXPECT_EQ(back.channels, img.channels);  // float32 + lossless ZIP: bit-exact
  EXPECT_THAT(back.group("geo."), ::testing::ElementsAre("geo.000", "geo.001"));
  EXPECT_THAT([&] { back.channel("app.000", path); },
              ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("no channel 'app.000'")));
  // Bad inputs.
  FloatImage bad = img;
  bad.channels["Z"].pop_back();
  EXPECT_THAT([&] { write_exr((dir / "bad.exr").string(), bad); },
              ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("channel 'Z' has 14 values")));
  EXPECT_FALSE(fs::exists(dir / "bad.exr"));
  std::ofstream((dir / "junk.exr").string()) << "not an exr";
  EXPECT_THAT([&] { read_exr((dir / "junk.exr").string()); },
              ::testing::ThrowsMessage<std::runtime_error>(HasSubstr("junk.exr: cannot read as OpenEXR")));
  EXPECT_THROW(read_exr((dir / "missing.exr").string()), std::runtime_error);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mvhr::scene
