#include "bench/splat/splat_cases.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <random>
#include <stdexcept>

#include "autodiff/ops_elementwise.h"
#include "autodiff/ops_reduce.h"
#include "geom/camera_io.h"
#include "splat/rasterize.h"
#include "splat/sh.h"
#include "util/memory.h"

namespace mvhr::bench {

using ad::Index;
using ad::Shape;

std::vector<SplatCaseSpec> default_splat_cases() {
  std::vector<SplatCaseSpec> out;
  for (int w : {256, 512})
    for (int n : {10000, 50000, 100000})
      for (int c : {3, 16}) {
        SplatCaseSpec s;
        s.name = "random" + std::to_string(w) + "_n" + std::to_string(n) + "_c" + std::to_string(c);
        s.n = n;
        s.width = s.height = w;
        s.channels = c;
        out.push_back(s);
      }
  return out;
}

SplatScene make_random_scene(int n, int width, int height, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> U(0.f, 1.f);
  std::normal_distribution<float> N(0.f, 1.f);
  SplatScene s;
  splat::GaussianCloud& c = s.cloud;
  c.sh_degree = 0;
  c.means = ad::Tensorf(Shape{n, 3});
  c.log_scales = ad::Tensorf(Shape{n, 3});
  c.quats = ad::Tensorf(Shape{n, 4});
  c.opacity_logits = ad::Tensorf(Shape{n});
  c.sh = ad::Tensorf(Shape{n, 1, 3});
  for (Index i = 0; i < n; ++i) {
    const float z = U(rng) * 6 + 2, un = U(rng) * 1.1f - 0.05f, vn = U(rng) * 1.1f - 0.05f;
    c.means[3 * i] = (un - 0.5f) * z;
    c.means[3 * i + 1] = (vn - 0.5f) * z;
    c.means[3 * i + 2] = z;
  }
  for (Index i = 0; i < 3 * n; ++i) c.log_scales[i] = N(rng) * 0.4f + std::log(0.02f);
  for (Index i = 0; i < n; ++i) {
    float q[4], nn = 0;
    for (float& v : q) {
      v = N(rng);
      nn += v * v;
    }
    for (int k = 0; k < 4; ++k) c.quats[4 * i + k] = q[k] / std::sqrt(nn);
  }
  for (Index i = 0; i < n; ++i) {
    const float o = U(rng) * 0.9f + 0.05f;
    c.opacity_logits[i] = std::log(o / (1 - o));
  }
  for (Index i = 0; i < 3 * n; ++i) c.sh[i] = (U(rng) - 0.5f) / float(splat::kShC0);
  geom::Camera& cam = s.camera;
  cam.name = "cam";
  cam.width = width;
  cam.height = height;
  cam.fx = cam.fy = width;
  cam.cx = width / 2.0;
  cam.cy = height / 2.0;
  const double a = 0.02;
  cam.R << std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a);
  cam.t = Eigen::Vector3d(0.01, -0.01, 0.02);
  return s;
}

struct SplatCase::State {
  SplatCaseSpec spec;
  SplatScene scene;
  ad::Tensorf features, weights;
  ad::Tapef tape;
  splat::RasterizeStats stats;
  double last_forward_ms = 0, last_backward_ms = 0;
};

SplatCase::SplatCase(const SplatCaseSpec& spec) : s_(std::make_unique<State>()) {
  s_->spec = spec;
  if (!spec.gaussians.empty()) {
    s_->scene.cloud = splat::read_gaussians_ply(spec.gaussians);
    bool found = false;
    for (const geom::Camera& c : geom::read_cameras(spec.cameras))
      if (c.name == spec.view) {
        s_->scene.camera = c;
        found = true;
      }
    if (!found) throw std::invalid_argument("no camera '" + spec.view + "' in " + spec.cameras);
  } else {
    s_->scene = make_random_scene(spec.n, spec.width, spec.height);
  }
  if (spec.channels < 3) throw std::invalid_argument("channels must be >= 3, got " + std::to_string(spec.channels));
  const Index n = s_->scene.cloud.size();
  const int F = spec.channels - 3;
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<float> U(0.f, 1.f);
  std::normal_distribution<float> N(0.f, 1.f);
  if (F > 0) {
    s_->features = ad::Tensorf(Shape{n, F});
    for (Index i = 0; i < s_->features.numel(); ++i) s_->features[i] = U(rng);
  }
  const geom::Camera& cam = s_->scene.camera;
  s_->weights = ad::Tensorf(Shape{cam.height, cam.width, splat::RenderLayout{F}.channels()});
  for (Index i = 0; i < s_->weights.numel(); ++i) s_->weights[i] = N(rng);
}

SplatCase::~SplatCase() = default;

const SplatScene& SplatCase::scene() const { return s_->scene; }

namespace {
double now_ms() {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

void SplatCase::forward_only() {
  State& s = *s_;
  s.tape.reset();
  auto guard = s.tape.no_grad();
  const splat::GaussianCloud& c = s.scene.cloud;
  splat::GaussianVars<float> g{s.tape.constant(c.means), s.tape.constant(c.log_scales),
                               s.tape.constant(c.quats), s.tape.constant(c.opacity_logits),
                               s.tape.constant(c.sh),    s.features.empty() ? ad::Varf() : s.tape.constant(s.features)};
  splat::rasterize(g, s.scene.camera, ad::Varf(), {}, &s.stats);
}

void SplatCase::forward_backward() {
  State& s = *s_;
  s.tape.reset();
  const splat::GaussianCloud& c = s.scene.cloud;
  const double t0 = now_ms();
  splat::GaussianVars<float> g{s.tape.input(c.means), s.tape.input(c.log_scales),
                               s.tape.input(c.quats), s.tape.input(c.opacity_logits),
                               s.tape.input(c.sh),    s.features.empty() ? ad::Varf() : s.tape.input(s.features)};
  ad::Varf out = splat::rasterize(g, s.scene.camera, ad::Varf(), {}, &s.stats);
  const double t1 = now_ms();
  // The loss Σ w ⊙ out is built outside both timings: backward_ms is the backward pass alone (its only extra work
  // is the loss's own VJP, one pass that hands w to the rasterizer as dL/dout, as PyTorch's expand + mul does).
  ad::Varf loss = ad::dot(out, s.tape.constant(s.weights));
  const double t1b = now_ms();
  s.tape.backward(loss);
  const double t2 = now_ms();
  s.last_forward_ms = t1 - t0;
  s.last_backward_ms = t2 - t1b;
}

SplatCase::Result SplatCase::run(int reps, int warmup) {
  reset_peak_rss();
  for (int i = 0; i < warmup; ++i) forward_backward();
  std::vector<double> fw, bw;
  for (int i = 0; i < reps; ++i) {
    const double t0 = now_ms();
    forward_only();
    fw.push_back(now_ms() - t0);
    forward_backward();
    bw.push_back(s_->last_backward_ms);
  }
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[v.size() / 2];
  };
  Result r;
  r.name = s_->spec.name;
  r.forward_ms = median(fw);
  r.backward_ms = median(bw);
  r.intersections = s_->stats.intersections;
  r.pairs = s_->stats.pairs;
  r.pairs_per_s = double(r.pairs) / ((r.forward_ms + r.backward_ms) * 1e-3);
  r.peak_rss_mb = peak_rss_mb();
  return r;
}

nlohmann::json SplatCase::Result::to_json() const {
  return {
      {"name", name},   {"forward_ms", forward_ms},   {"backward_ms", backward_ms}, {"intersections", intersections},
      {"pairs", pairs}, {"pairs_per_s", pairs_per_s}, {"peak_rss_mb", peak_rss_mb}};
}

}  // namespace mvhr::bench
