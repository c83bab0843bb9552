// mvhr render: renders a 3DGS .ply from one camera of a cameras.json into an EXR (float R, G, B, A [, Z]) or an
// 8-bit PNG (RGB with --background, else RGBA).
#include <algorithm>
#include <cmath>
#include <iostream>
#include <opencv2/core.hpp>
#include <sstream>

#include "apps/args.h"
#include "apps/commands.h"
#include "geom/camera_io.h"
#include "scene/exr.h"
#include "splat/ply.h"
#include "splat/rasterize.h"
#include "util/log.h"

namespace mvhr::cli {

namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
  if (s.size() < suffix.size()) return false;
  std::string tail = s.substr(s.size() - suffix.size());
  std::transform(tail.begin(), tail.end(), tail.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return tail == suffix;
}

}  // namespace

int cmd_render(std::span<const std::string> args) {
  ArgParser p("mvhr render",
              "Renders 3D Gaussians (a 3DGS .ply) from one camera of a cameras.json with the splat rasterizer.\n"
              "EXR output holds float channels R, G, B, A (and Z, the expected depth, with --depth); PNG is\n"
              "8-bit RGB with --background, RGBA otherwise.");
  p.required_option("gaussians", "FILE", "Gaussians .ply (3DGS layout)")
      .required_option("cameras", "FILE", "cameras.json")
      .required_option("view", "NAME", "camera name in cameras.json")
      .required_option("out", "FILE", "output image, .exr or .png")
      .option("sh-degree", "D", "SH degree to use (default: the file's)")
      .option("background", "R,G,B", "background colour in [0, 1]")
      .flag("depth", "EXR only: add a Z channel (expected camera-space depth, 0 where alpha = 0)");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  const std::string out = a.get("out");
  const bool exr = ends_with(out, ".exr"), png = ends_with(out, ".png");
  if (!exr && !png) throw UsageError("--out must end in .exr or .png, got '" + out + "'");
  if (png && a.flag("depth")) throw UsageError("--depth needs an .exr output");
  splat::RasterizeOptions opt;
  if (a.has("sh-degree")) opt.sh_degree = int(a.get_int("sh-degree"));
  const bool has_bg = a.has("background");
  if (has_bg) {
    std::stringstream ss(a.get("background"));
    std::string item;
    std::vector<double> v;
    while (std::getline(ss, item, ',')) {
      try {
        std::size_t used = 0;
        v.push_back(std::stod(item, &used));
        if (used != item.size()) throw std::invalid_argument("");
      } catch (const std::exception&) {
        throw UsageError("--background: expected three numbers r,g,b, got '" + a.get("background") + "'");
      }
    }
    if (v.size() != 3)
      throw UsageError("--background: expected three numbers r,g,b, got '" + a.get("background") + "'");
    opt.background = {v[0], v[1], v[2]};
  }
  if (const std::string m = opt.validate(); !m.empty()) throw UsageError("invalid option: " + m);

  const splat::GaussianCloud cloud = splat::read_gaussians_ply(a.get("gaussians"));
  const std::vector<geom::Camera> cams = geom::read_cameras(a.get("cameras"));
  const std::string view = a.get("view");
  const geom::Camera* cam = nullptr;
  std::vector<std::string> names;
  for (const geom::Camera& c : cams) {
    names.push_back(c.name);
    if (c.name == view) cam = &c;
  }
  if (!cam) {
    std::string known;
    for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
    throw UsageError("--view: no camera '" + view + "' in " + a.get("cameras") + " (cameras: " + known + ")");
  }
  if (opt.sh_degree > cloud.sh_degree)
    throw UsageError("--sh-degree " + std::to_string(opt.sh_degree) + ": " + a.get("gaussians") + " holds SH degree " +
                     std::to_string(cloud.sh_degree));

  ad::Tapef tape;
  auto guard = tape.no_grad();
  splat::GaussianVars<float> g{tape.constant(cloud.means), tape.constant(cloud.log_scales),
                               tape.constant(cloud.quats), tape.constant(cloud.opacity_logits),
                               tape.constant(cloud.sh),    {}};
  splat::RasterizeStats stats;
  const ad::Varf img = splat::rasterize(g, *cam, ad::Varf(), opt, &stats);
  MVHR_LOG(INFO) << "render: " << cloud.size() << " Gaussians, " << stats.visible << " visible, " << stats.intersections
                 << " tile intersections, " << cam->width << "x" << cam->height;
  const int W = cam->width, H = cam->height;
  const splat::RenderLayout L{0};
  const int C = L.channels();
  const float* v = img.value().data();

  if (exr) {
    const bool depth = a.flag("depth");
    scene::FloatImage im;
    im.width = W;
    im.height = H;
    const std::size_t np = std::size_t(W) * H;
    const char* names[5] = {"R", "G", "B", "A", "Z"};
    std::vector<float>* plane[5] = {};
    for (int c = 0; c < (depth ? 5 : 4); ++c) (plane[c] = &im.channels[names[c]])->resize(np);
    for (std::size_t i = 0; i < np; ++i) {
      for (int c = 0; c < 3; ++c) (*plane[c])[i] = v[i * C + c];
      const float alpha = v[i * C + L.alpha()];
      (*plane[3])[i] = alpha;
      if (depth) (*plane[4])[i] = alpha > 0 ? v[i * C + L.depth()] / alpha : 0.f;
    }
    scene::write_exr(out, im);
  } else {
    const int ch = has_bg ? 3 : 4;
    cv::Mat m(H, W, ch == 3 ? CV_8UC3 : CV_8UC4);
    auto to8 = [](float x) { return std::uint8_t(std::lround(std::clamp(x, 0.f, 1.f) * 255.f)); };
    for (int r = 0; r < H; ++r)
      for (int c = 0; c < W; ++c) {
        const float* px = v + (std::size_t(r) * W + c) * C;
        std::uint8_t* o = m.ptr<std::uint8_t>(r) + c * ch;
        o[0] = to8(px[2]);  // OpenCV stores BGR(A)
        o[1] = to8(px[1]);
        o[2] = to8(px[0]);
        if (ch == 4) o[3] = to8(px[L.alpha()]);
      }
    scene::write_png(out, m);
  }
  std::cout << out << std::endl;
  return 0;
}

}  // namespace mvhr::cli
