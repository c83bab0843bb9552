#include "splat/rasterize.h"

#include <algorithm>
#include <cmath>
#include <span>
#include <stdexcept>
#include <string>

#include "autodiff/op_helpers.h"
#include "splat/binning.h"
#include "splat/blend.h"
#include "splat/frame.h"
#include "splat/projection.h"
#include "splat/sh.h"

// The public op: checks its inputs, runs the stages (splat/projection.cc, splat/binning.cc, splat/blend_forward.cc)
// and records a context whose backward runs their VJPs in reverse (splat/blend_backward.cc, splat/projection.cc).

namespace mvhr::splat {

using ad::Index;

std::string RasterizeOptions::validate() const {
  if (sh_degree < -1 || sh_degree > 3) return "sh_degree = " + std::to_string(sh_degree) + ": must be -1 or in 0..3";
  for (int c = 0; c < 3; ++c)
    if (!std::isfinite(background[std::size_t(c)]))
      return "background[" + std::to_string(c) + "] = " + std::to_string(background[std::size_t(c)]) +
             ": must be finite";
  if (stop_after_active && active.empty()) return "stop_after_active needs active (the Gaussians it stops after)";
  return "";
}

namespace {

using namespace detail;

CamParams make_cam(const geom::Camera& c, const geom::Vector6d* delta) {
  CamParams p;
  p.width = c.width;
  p.height = c.height;
  p.fx = c.fx;
  p.fy = c.fy;
  p.cx = c.cx;
  p.cy = c.cy;
  p.extrinsics = geom::PerturbedExtrinsics(c, delta);
  p.center = -(p.extrinsics.R().transpose() * p.extrinsics.t());
  return p;
}

// Projects every Gaussian and bins the visible ones into tiles (depth order, ties by index).
template <class T>
Frame<T> build_frame(ad::Tape<T>& tape, const Inputs<T>& in, const CamParams& cam, bool antialiased,
                     RasterizeStats* stats) {
  Frame<T> f;
  f.D = in.D;
  f.tiles_x = (cam.width + kTileSize - 1) / kTileSize;
  f.tiles_y = (cam.height + kTileSize - 1) / kTileSize;
  f.proj = arena_array<Proj<T>>(tape, in.n);
  f.colours = arena_array<T>(tape, in.n * 4);
  f.feat = in.feat;
  f.F = in.F;
  project_gaussians(in, cam, antialiased, f.proj.data(), f.colours.data());
  bin_gaussians(tape, f, stats);
  return f;
}

// What backward reads, and nothing else: the inputs' tape ids, the camera, three options, the SH layout, per pixel
// T_final and the last contributor, and the forward's frame (arena memory the forward needs anyway).
template <class T>
class RasterizeCtx final : public ad::BackwardCtx<T> {
 public:
  RasterizeCtx(const std::array<int, 7>& ids, const CamParams& cam, const RasterizeOptions& opt, int degree, int K,
               std::span<T> T_final, std::span<std::int32_t> last, const Frame<T>& f)
      : ids_(ids),
        cam_(cam),
        background_(opt.background),
        antialiased_(opt.antialiased),
        detach_geometry_(opt.detach_geometry),
        degree_(degree),
        K_(K),
        T_final_(T_final),
        last_(last),
        frame_(f) {}
  void backward(ad::Tape<T>& tape, int out) override;
  const char* name() const override { return "splat::rasterize"; }

 private:
  std::array<int, 7> ids_;  // means, log_scales, quats, opacity_logits, sh, features, pose_delta (−1: absent)
  CamParams cam_;
  std::array<double, 3> background_;
  bool antialiased_, detach_geometry_;
  int degree_, K_;                // the SH degree used and the coefficients per colour in sh
  std::span<T> T_final_;          // [H·W]
  std::span<std::int32_t> last_;  // [H·W]
  Frame<T> frame_;                // projection, colours and tile lists of the forward pass (in the tape's arena)
};

template <class T>
Inputs<T> inputs_from_tape(ad::Tape<T>& tape, const std::array<int, 7>& ids, int degree, int K, int F) {
  Inputs<T> in;
  in.means = tape.value(ids[0]).data();
  in.n = tape.value(ids[0]).rows();
  in.log_scales = tape.value(ids[1]).data();
  in.quats = tape.value(ids[2]).data();
  in.opac = tape.value(ids[3]).data();
  in.sh = tape.value(ids[4]).data();
  in.feat = ids[5] >= 0 ? tape.value(ids[5]).data() : nullptr;
  in.degree = degree;
  in.K = K;
  in.F = F;
  in.D = 3 + F + 1;
  return in;
}

template <class T>
void RasterizeCtx<T>::backward(ad::Tape<T>& tape, int out) {
  const ad::TensorRef<T> dout = tape.grad(out);
  if (dout.empty()) return;
  const Frame<T>& f = frame_;  // the forward's projection and tile lists (inputs are unchanged since)
  const Inputs<T> in = inputs_from_tape(tape, ids_, degree_, K_, f.F);
  const T bg[3] = {T(background_[0]), T(background_[1]), T(background_[2])};
  const bool detach = detach_geometry_;
  const std::span<T> slots = blend_backward(tape, f, cam_, bg, detach, dout.data(), T_final_.data(), last_.data());
  // Per Gaussian: sum its slots in tile order, then the projection VJP.
  ProjectionGrads<T> g;
  if (!detach) {
    g.means = tape.grad_acc(ids_[0]);
    g.log_scales = tape.grad_acc(ids_[1]);
    g.quats = tape.grad_acc(ids_[2]);
    g.opacity_logits = tape.grad_acc(ids_[3]);
    if (ids_[6] >= 0) g.pose_delta = tape.grad_acc(ids_[6]);
  }
  g.sh = tape.grad_acc(ids_[4]);
  if (ids_[5] >= 0) g.features = tape.grad_acc(ids_[5]);
  // Inputs that need no gradient (constants, e.g. fixed positions) get a scratch buffer, so the VJP writes
  // unconditionally; the features' buffer is only written when present.
  auto or_scratch = [&](ad::TensorRef<T>& buf, Index cols) {
    if (buf.empty()) buf = tape.alloc_zero(ad::Shape{in.n, cols});
  };
  if (!detach) {
    or_scratch(g.means, 3);
    or_scratch(g.log_scales, 3);
    or_scratch(g.quats, 4);
    or_scratch(g.opacity_logits, 1);
  }
  or_scratch(g.sh, Index(K_) * 3);
  project_gaussians_vjp(tape, in, cam_, f, antialiased_, detach, slots.data(), g);
}

int sh_degree_of(Index K) {
  for (int d = 0; d <= 3; ++d)
    if (sh_coeffs(d) == K) return d;
  return -1;
}

}  // namespace

template <class T>
ad::Var<T> rasterize(const GaussianVars<T>& g, const geom::Camera& camera, const ad::Var<T>& pose_delta,
                     const RasterizeOptions& opt, RasterizeStats* stats) {
  static constexpr const char* kOp = "splat::rasterize";
  ad::Tape<T>& tape = ad::same_tape(kOp, g.means, g.log_scales, g.quats, g.opacity_logits, g.sh);
  if (const std::string msg = opt.validate(); !msg.empty())
    throw std::invalid_argument(std::string(kOp) + ": invalid options: " + msg);
  if (const std::string msg = camera.validate(); !msg.empty())
    throw std::invalid_argument(std::string(kOp) + ": camera \"" + camera.name + "\": " + msg);
  const ad::Shape& ms = g.means.shape();
  if (ms.rank() != 2 || ms[1] != 3) ad::shape_error(kOp, "means", "[N, 3]", ms);
  const Index n = ms[0];
  const std::string N = std::to_string(n);
  if (g.log_scales.shape() != ad::Shape{n, 3})
    ad::shape_error(kOp, "log_scales", "[" + N + ", 3]", g.log_scales.shape());
  if (g.quats.shape() != ad::Shape{n, 4}) ad::shape_error(kOp, "quats", "[" + N + ", 4]", g.quats.shape());
  const ad::Shape& os = g.opacity_logits.shape();
  if (!(os == ad::Shape{n} || os == ad::Shape{n, 1}))
    ad::shape_error(kOp, "opacity_logits", "[" + N + "] or [" + N + ", 1]", os);
  const ad::Shape& ss = g.sh.shape();
  if (ss.rank() != 3 || ss[0] != n || ss[2] != 3 || sh_degree_of(ss[1]) < 0)
    ad::shape_error(kOp, "sh", "[" + N + ", K, 3] with K in {1, 4, 9, 16}", ss);
  const int K = int(ss[1]);
  const int max_degree = sh_degree_of(K);
  if (opt.sh_degree > max_degree)
    throw std::invalid_argument(std::string(kOp) + ": sh_degree = " + std::to_string(opt.sh_degree) +
                                " but sh holds only degree " + std::to_string(max_degree));
  const int degree = opt.sh_degree < 0 ? max_degree : opt.sh_degree;
  int F = 0;
  if (g.features.valid()) {
    ad::same_tape(kOp, g.means, g.features);
    const ad::Shape& fs = g.features.shape();
    if (fs.rank() != 2 || fs[0] != n) ad::shape_error(kOp, "features", "[" + N + ", F]", fs);
    F = int(fs[1]);
    if (F > 240)
      throw std::invalid_argument(std::string(kOp) + ": at most 240 feature channels, got " + std::to_string(F));
  }
  geom::Vector6d dv;
  const bool has_delta = pose_delta.valid();
  if (has_delta) {
    ad::same_tape(kOp, g.means, pose_delta);
    const ad::Shape& ds = pose_delta.shape();
    if (!(ds == ad::Shape{6}) && !(ds == ad::Shape{1, 6}))
      ad::shape_error(kOp, "pose_delta", "[6] (or an empty Var)", ds);
    for (int k = 0; k < 6; ++k) dv[k] = double(pose_delta.value()[k]);
    for (int k = 0; k < 6; ++k)
      if (!std::isfinite(dv[k])) throw std::invalid_argument(std::string(kOp) + ": pose_delta must be finite");
  }
  const CamParams cam = make_cam(camera, has_delta ? &dv : nullptr);
  std::array<int, 7> ids = {g.means.id(),
                            g.log_scales.id(),
                            g.quats.id(),
                            g.opacity_logits.id(),
                            g.sh.id(),
                            g.features.valid() ? g.features.id() : -1,
                            has_delta ? pose_delta.id() : -1};
  if (!opt.active.empty() && Index(opt.active.size()) != n)
    throw std::invalid_argument(std::string(kOp) + ": active has " + std::to_string(opt.active.size()) +
                                " entries for " + N + " Gaussians");
  const Inputs<T> in = inputs_from_tape(tape, ids, degree, K, F);
  Frame<T> f = build_frame(tape, in, cam, opt.antialiased, stats);
  std::span<const std::int32_t> tile_end;  // where each tile's blending stops (empty: at its list's end)
  if (!opt.active.empty()) tile_end = active_tile_ends(tape, f, opt.active, opt.stop_after_active);

  const int H = camera.height, W = camera.width, C = in.D + 1;
  ad::TensorRef<T> out = tape.alloc(ad::Shape{H, W, C});
  std::span<T> T_final = arena_array<T>(tape, Index(H) * W);
  std::span<std::int32_t> last = arena_array<std::int32_t>(tape, Index(H) * W);
  const T bg[3] = {T(opt.background[0]), T(opt.background[1]), T(opt.background[2])};
  const std::int64_t pairs = blend_forward(tape, f, cam, tile_end, bg, out.data(), T_final.data(), last.data());
  if (stats) stats->pairs = pairs;

  ad::Var<T> inputs_arr[7] = {g.means, g.log_scales, g.quats, g.opacity_logits, g.sh};
  int ni = 5;
  if (g.features.valid()) inputs_arr[ni++] = g.features;
  if (has_delta) inputs_arr[ni++] = pose_delta;
  ad::Var<T> result = tape.template record_n<RasterizeCtx<T>>(
      out, std::span<const ad::Var<T>>(inputs_arr, std::size_t(ni)), ids, cam, opt, degree, K, T_final, last, f);
  return result;
}

template ad::Var<float> rasterize(const GaussianVars<float>&, const geom::Camera&, const ad::Var<float>&,
                                  const RasterizeOptions&, RasterizeStats*);
template ad::Var<double> rasterize(const GaussianVars<double>&, const geom::Camera&, const ad::Var<double>&,
                                   const RasterizeOptions&, RasterizeStats*);

}  // namespace mvhr::splat
