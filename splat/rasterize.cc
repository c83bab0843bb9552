#include "splat/rasterize.h"

#include <omp.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>
#include <span>
#include <stdexcept>
#include <type_traits>
#include <vector>

#include "autodiff/op_helpers.h"
#include "autodiff/parallel.h"
#include "geom/se3.h"
#include "splat/lanes.h"
#include "splat/sh.h"

namespace mvhr::splat {

using ad::Index;

std::string RasterizeOptions::validate() const {
  if (sh_degree < -1 || sh_degree > 3) return "sh_degree = " + std::to_string(sh_degree) + ": must be -1 or in 0..3";
  for (int c = 0; c < 3; ++c)
    if (!std::isfinite(background[std::size_t(c)]))
      return "background[" + std::to_string(c) + "] = " + std::to_string(background[std::size_t(c)]) +
             ": must be finite";
  return "";
}

namespace {

using Mat3d = Eigen::Matrix3d;
using Vec3d = Eigen::Vector3d;

// The camera as the kernels see it: the effective extrinsics and what the δ-gradient needs.
struct CamParams {
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  Mat3d R0, Rd, R, J_l, D;  // R = Rd·R0 (effective); J_l, D for δ
  Vec3d t0, t, center;      // t = Rd·t0 + J_l ρ; center = −Rᵀt
  bool has_delta = false;
};

CamParams make_cam(const geom::Camera& c, const double* delta) {
  CamParams p;
  p.width = c.width;
  p.height = c.height;
  p.fx = c.fx;
  p.fy = c.fy;
  p.cx = c.cx;
  p.cy = c.cy;
  p.R0 = c.R;
  p.t0 = c.t;
  p.Rd.setIdentity();
  p.J_l.setIdentity();
  p.D.setZero();
  p.R = c.R;
  p.t = c.t;
  if (delta) {
    p.has_delta = true;
    const Vec3d rho(delta[0], delta[1], delta[2]), phi(delta[3], delta[4], delta[5]);
    p.Rd = geom::so3_exp(phi);
    p.J_l = geom::so3_left_jacobian(phi);
    p.D = geom::se3_translation_jacobian(phi, rho);
    p.R = p.Rd * c.R;
    p.t = p.Rd * c.t + p.J_l * rho;
  }
  p.center = -(p.R.transpose() * p.t);
  return p;
}

// Borrowed input values (rows per Gaussian).
template <class T>
struct Inputs {
  Index n = 0;
  int K = 1, degree = 0, F = 0, D = 4;  // D = rendered channels: 3 + F + 1 (depth)
  const T *means = nullptr, *log_scales = nullptr, *quats = nullptr, *opac = nullptr, *sh = nullptr, *feat = nullptr;
};

// One projected Gaussian. x0 > x1 marks a culled one.
template <class T>
struct Proj {
  T mx, my;      // mean2d
  T ca, cb, cc;  // conic [[ca, cb], [cb, cc]] = Σ'⁻¹
  T op;          // effective opacity (× compensation)
  T sigma_max;   // ln(255·op) + slack: beyond it α < 1/255 for sure
  T depth;
  int x0, x1, y0, y1;  // inclusive pixel box of the pixel centres within the extent, clipped to the image
};

template <class T>
using M3 = Eigen::Matrix<T, 3, 3>;
template <class T>
using V3 = Eigen::Matrix<T, 3, 1>;

template <class T>
M3<T> quat_to_rotmat(T w, T x, T y, T z) {
  M3<T> R;
  R << T(1) - T(2) * (y * y + z * z), T(2) * (x * y - w * z), T(2) * (x * z + w * y),  //
      T(2) * (x * y + w * z), T(1) - T(2) * (x * x + z * z), T(2) * (y * z - w * x),   //
      T(2) * (x * z - w * y), T(2) * (y * z + w * x), T(1) - T(2) * (x * x + y * y);
  return R;
}

// Everything the forward pass computes for one Gaussian, kept for its VJP.
template <class T>
struct ProjWork {
  bool visible = false;
  V3<T> m, p, qh, s, dir, vdir;
  T qnorm, z, ux, uy, sig, comp, A, B, C, A0, C0, det, det0;
  bool clamp_x, clamp_y;
  M3<T> Rq, M, Sig, Sc;
  Eigen::Matrix<T, 2, 3> J;
  T rgb_raw[3];
  T basis[16];
};

// Projects Gaussian i (forward). Writes proj, its colour and depth (rgbz [4]) and the intermediates into w.
template <class T>
void project_one(const Inputs<T>& in, const CamParams& cam, const M3<T>& Rc, const V3<T>& tc, const V3<T>& center,
                 bool antialiased, Index i, Proj<T>& out, T* rgbz, ProjWork<T>& w) {
  out.x0 = 1;
  out.x1 = 0;
  w.visible = false;
  w.m = V3<T>(in.means[3 * i], in.means[3 * i + 1], in.means[3 * i + 2]);
  w.p = Rc * w.m + tc;
  w.z = w.p.z();
  if (!(w.z > T(kNear))) return;
  const T fx = T(cam.fx), fy = T(cam.fy), cx = T(cam.cx), cy = T(cam.cy);
  const T* q = in.quats + 4 * i;
  w.qnorm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (!(w.qnorm > T(0))) return;
  const T qw = q[0] / w.qnorm, qx = q[1] / w.qnorm, qy = q[2] / w.qnorm, qz = q[3] / w.qnorm;
  w.Rq = quat_to_rotmat(qw, qx, qy, qz);
  w.s = V3<T>(std::exp(in.log_scales[3 * i]), std::exp(in.log_scales[3 * i + 1]), std::exp(in.log_scales[3 * i + 2]));
  w.M = w.Rq * w.s.asDiagonal();
  w.Sig = w.M * w.M.transpose();
  w.Sc = Rc * w.Sig * Rc.transpose();
  const T W = T(cam.width), H = T(cam.height);
  const T tan_x = T(0.5) * W / fx, tan_y = T(0.5) * H / fy;
  const T lim_xp = (W - cx) / fx + T(kFovClamp - 1) * tan_x, lim_xn = cx / fx + T(kFovClamp - 1) * tan_x;
  const T lim_yp = (H - cy) / fy + T(kFovClamp - 1) * tan_y, lim_yn = cy / fy + T(kFovClamp - 1) * tan_y;
  const T rx = w.p.x() / w.z, ry = w.p.y() / w.z;
  w.ux = std::clamp(rx, -lim_xn, lim_xp);
  w.uy = std::clamp(ry, -lim_yn, lim_yp);
  w.clamp_x = w.ux != rx;
  w.clamp_y = w.uy != ry;
  w.J << fx / w.z, T(0), -fx * w.ux / w.z, T(0), fy / w.z, -fy * w.uy / w.z;
  const Eigen::Matrix<T, 2, 2> S2 = w.J * w.Sc * w.J.transpose();
  w.A0 = S2(0, 0);
  w.C0 = S2(1, 1);
  w.B = T(0.5) * (S2(0, 1) + S2(1, 0));
  w.A = w.A0 + T(kDilation);
  w.C = w.C0 + T(kDilation);
  w.det = w.A * w.C - w.B * w.B;
  if (!(w.det > T(0))) return;
  w.det0 = w.A0 * w.C0 - w.B * w.B;
  w.comp = antialiased ? std::sqrt(std::max(T(0), w.det0 / w.det)) : T(1);
  w.sig = T(1) / (T(1) + std::exp(-in.opac[i]));
  const T o = w.sig * w.comp;
  if (!(o >= T(kAlphaMin))) return;
  out.ca = w.C / w.det;
  out.cb = -w.B / w.det;
  out.cc = w.A / w.det;
  out.op = o;
  const T log_o = std::log(T(255) * o);  // α = o·exp(−σ) ≥ 1/255 ⇔ σ ≤ ln(255·o)
  out.sigma_max = log_o + T(1e-3);
  out.mx = fx * w.p.x() / w.z + cx;
  out.my = fy * w.p.y() / w.z + cy;
  out.depth = w.z;
  const T e = std::min(T(kMaxExtent), std::sqrt(T(2) * log_o));
  const T ext_x = std::ceil(e * std::sqrt(w.A)), ext_y = std::ceil(e * std::sqrt(w.C));
  // Pixel centres j + 0.5 with |mx − (j + 0.5)| ≤ ext_x.
  const T fx0 = std::ceil(out.mx - ext_x - T(0.5)), fx1 = std::floor(out.mx + ext_x - T(0.5));
  const T fy0 = std::ceil(out.my - ext_y - T(0.5)), fy1 = std::floor(out.my + ext_y - T(0.5));
  if (!(fx1 >= T(0) && fx0 <= W - T(1) && fy1 >= T(0) && fy0 <= H - T(1))) return;
  out.x0 = int(std::max(T(0), fx0));
  out.x1 = int(std::min(W - T(1), fx1));
  out.y0 = int(std::max(T(0), fy0));
  out.y1 = int(std::min(H - T(1), fy1));
  // RGB from SH, and the depth.
  w.vdir = w.m - center;
  const T vn = w.vdir.norm();
  w.dir = vn > T(0) ? V3<T>(w.vdir / vn) : V3<T>(T(0), T(0), T(1));
  sh_basis<T>(in.degree, w.dir.x(), w.dir.y(), w.dir.z(), w.basis, nullptr);
  const int nb = sh_coeffs(in.degree);
  const T* shi = in.sh + Index(in.K) * 3 * i;
  for (int c = 0; c < 3; ++c) {
    T v = T(0.5);
    for (int k = 0; k < nb; ++k) v += w.basis[k] * shi[3 * k + c];
    w.rgb_raw[c] = v;
    rgbz[c] = std::max(T(0), v);
  }
  rgbz[3] = w.z;
  w.visible = true;
}

// The per-call geometry: projected Gaussians, colours and tile lists (all in the tape's arena).
template <class T>
struct Frame {
  Index n = 0;
  int D = 4, tiles_x = 0, tiles_y = 0;
  std::span<Proj<T>> proj;  // [N]
  std::span<T> colours;     // [N, 4] RGB and depth
  const T* feat = nullptr;  // [N, F] the feature channels (the input's values)
  int F = 0;
  std::span<std::int32_t> tile_off;   // [tiles + 1]
  std::span<std::int32_t> tile_list;  // [intersections] Gaussian ids, per tile front to back
  std::span<std::int32_t> vis;        // [visible] ids in depth order
  std::span<std::int32_t> g_off;      // [visible + 1] offsets into g_slots
  std::span<std::int32_t> g_slots;    // [intersections] positions in tile_list of each visible Gaussian
  std::span<std::uint8_t> tile_on;    // [tiles] rendered tiles (RasterizeOptions::active); empty: every tile
  bool on(int tile) const { return tile_on.empty() || tile_on[std::size_t(tile)] != 0; }
};

template <class U, class T>
std::span<U> arena_array(ad::Tape<T>& tape, Index n) {
  static_assert(alignof(U) <= 64);
  const Index elems = std::max<Index>(1, (n * Index(sizeof(U)) + Index(sizeof(T)) - 1) / Index(sizeof(T)));
  T* mem = tape.alloc(ad::Shape{elems}).data();
  return {reinterpret_cast<U*>(mem), std::size_t(n)};
}

// Sorts ids by (depth, id). The ids come in increasing order, so a stable sort on depth alone breaks ties by index.
// float: LSD radix sort on the bits of the (positive) depth, 4 passes of 8 bits; double: std::sort on pairs.
template <class T>
void sort_by_depth(ad::Tape<T>& tape, const Proj<T>* proj, std::span<std::int32_t> ids) {
  const Index n = Index(ids.size());
  if constexpr (std::is_same_v<T, float>) {
    std::span<std::uint64_t> a = arena_array<std::uint64_t>(tape, n), b = arena_array<std::uint64_t>(tape, n);
    for (Index k = 0; k < n; ++k) {
      std::uint32_t bits;
      std::memcpy(&bits, &proj[ids[std::size_t(k)]].depth, sizeof(bits));  // depth > 0.01: bits are monotone
      a[std::size_t(k)] = (std::uint64_t(bits) << 32) | std::uint32_t(ids[std::size_t(k)]);
    }
    for (int pass = 0; pass < 4; ++pass) {
      const int shift = 32 + 8 * pass;
      std::size_t count[257] = {0};
      for (Index k = 0; k < n; ++k) ++count[((a[std::size_t(k)] >> shift) & 255) + 1];
      for (int d = 0; d < 256; ++d) count[d + 1] += count[d];
      for (Index k = 0; k < n; ++k) b[count[(a[std::size_t(k)] >> shift) & 255]++] = a[std::size_t(k)];
      std::swap(a, b);
    }
    for (Index k = 0; k < n; ++k) ids[std::size_t(k)] = std::int32_t(a[std::size_t(k)] & 0xffffffffu);
  } else {
    std::span<std::pair<T, std::int32_t>> keys = arena_array<std::pair<T, std::int32_t>>(tape, n);
    for (Index k = 0; k < n; ++k) keys[std::size_t(k)] = {proj[ids[std::size_t(k)]].depth, ids[std::size_t(k)]};
    std::sort(keys.begin(), keys.end());
    for (Index k = 0; k < n; ++k) ids[std::size_t(k)] = keys[std::size_t(k)].second;
  }
}

// The tiles a visible Gaussian's pixel box touches, inclusive.
struct TileRect {
  int tx0, tx1, ty0, ty1;
};

// Projects every Gaussian and bins the visible ones into tiles (depth order, ties by index).
template <class T>
Frame<T> build_frame(ad::Tape<T>& tape, const Inputs<T>& in, const CamParams& cam, bool antialiased,
                     RasterizeStats* stats) {
  Frame<T> f;
  f.n = in.n;
  f.D = in.D;
  f.tiles_x = (cam.width + kTileSize - 1) / kTileSize;
  f.tiles_y = (cam.height + kTileSize - 1) / kTileSize;
  const Index ntiles = Index(f.tiles_x) * f.tiles_y;
  f.proj = arena_array<Proj<T>>(tape, in.n);
  f.colours = arena_array<T>(tape, in.n * 4);
  f.feat = in.feat;
  f.F = in.F;
  const M3<T> Rc = cam.R.cast<T>();
  const V3<T> tc = cam.t.cast<T>(), center = cam.center.cast<T>();
  Proj<T>* proj = f.proj.data();
  T* colours = f.colours.data();
  ad::parallel_for(in.n, 400, [&](Index s, Index e) {
    for (Index i = s; i < e; ++i) {
      ProjWork<T> w;
      project_one(in, cam, Rc, tc, center, antialiased, i, proj[i], colours + i * 4, w);
    }
  });
  // Visible Gaussians in (depth, index) order.
  Index nvis = 0;
  for (Index i = 0; i < in.n; ++i) nvis += proj[i].x0 <= proj[i].x1;
  f.vis = arena_array<std::int32_t>(tape, nvis);
  {
    Index k = 0;
    for (Index i = 0; i < in.n; ++i)
      if (proj[i].x0 <= proj[i].x1) f.vis[std::size_t(k++)] = std::int32_t(i);
  }
  sort_by_depth(tape, proj, f.vis);
  // Count intersections per tile, then fill the tile lists in depth order. The depth order is cut into chunks fixed
  // by nvis alone; each chunk counts its (Gaussian, tile) pairs per tile, the offsets follow by prefix sums over
  // (tile, chunk), and each chunk fills its own ranges: the lists equal those of one serial pass, on any number of
  // threads.
  const int nchunks = int(std::clamp<Index>(nvis / 2048, 1, 16));
  const Index chunk = (nvis + nchunks - 1) / nchunks;
  std::span<TileRect> rects = arena_array<TileRect>(tape, nvis);
  std::span<std::int32_t> hist = arena_array<std::int32_t>(tape, Index(nchunks) * ntiles);  // [chunks, tiles]
  std::span<std::int64_t> chunk_total = arena_array<std::int64_t>(tape, nchunks + 1);
  f.g_off = arena_array<std::int32_t>(tape, nvis + 1);
  const int tiles_x = f.tiles_x;
#pragma omp parallel for schedule(static) if (nchunks > 1)
  for (int c = 0; c < nchunks; ++c) {
    std::int32_t* h = hist.data() + Index(c) * ntiles;
    std::fill(h, h + ntiles, 0);
    std::int64_t n = 0;
    for (Index k = c * chunk; k < std::min(nvis, (c + 1) * chunk); ++k) {
      const Proj<T>& P = proj[f.vis[std::size_t(k)]];
      const TileRect r{P.x0 / kTileSize, P.x1 / kTileSize, P.y0 / kTileSize, P.y1 / kTileSize};
      rects[std::size_t(k)] = r;
      f.g_off[std::size_t(k)] = std::int32_t(std::min<std::int64_t>(n, INT32_MAX));  // local; + chunk base below
      for (int ty = r.ty0; ty <= r.ty1; ++ty)
        for (int tx = r.tx0; tx <= r.tx1; ++tx) ++h[ty * tiles_x + tx];
      n += std::int64_t(r.tx1 - r.tx0 + 1) * (r.ty1 - r.ty0 + 1);
    }
    chunk_total[std::size_t(c) + 1] = n;
  }
  chunk_total[0] = 0;
  for (int c = 0; c < nchunks; ++c) chunk_total[std::size_t(c) + 1] += chunk_total[std::size_t(c)];
  const std::int64_t total = chunk_total[std::size_t(nchunks)];
  if (total > std::int64_t(INT32_MAX)) throw std::invalid_argument("rasterize: more than 2^31 tile intersections");
  f.g_off[std::size_t(nvis)] = std::int32_t(total);
  // tile_off[t] = Σ_{t' < t} Σ_c hist[c, t']; hist[c, t] becomes chunk c's first slot in tile t.
  f.tile_off = arena_array<std::int32_t>(tape, ntiles + 1);
  std::int32_t run = 0;
  for (Index t = 0; t < ntiles; ++t) {
    f.tile_off[std::size_t(t)] = run;
    for (int c = 0; c < nchunks; ++c) {
      const std::int32_t cnt = hist[std::size_t(Index(c) * ntiles + t)];
      hist[std::size_t(Index(c) * ntiles + t)] = run;
      run += cnt;
    }
  }
  f.tile_off[std::size_t(ntiles)] = run;
  f.tile_list = arena_array<std::int32_t>(tape, total);
  f.g_slots = arena_array<std::int32_t>(tape, total);
#pragma omp parallel for schedule(static) if (nchunks > 1)
  for (int c = 0; c < nchunks; ++c) {
    std::int32_t* cursor = hist.data() + Index(c) * ntiles;
    const std::int32_t base = std::int32_t(chunk_total[std::size_t(c)]);
    for (Index k = c * chunk; k < std::min(nvis, (c + 1) * chunk); ++k) {
      const std::int32_t g = f.vis[std::size_t(k)];
      const TileRect r = rects[std::size_t(k)];
      std::int32_t j = (f.g_off[std::size_t(k)] += base);
      for (int ty = r.ty0; ty <= r.ty1; ++ty)
        for (int tx = r.tx0; tx <= r.tx1; ++tx) {
          const std::int32_t slot = cursor[ty * tiles_x + tx]++;
          f.tile_list[std::size_t(slot)] = g;
          f.g_slots[std::size_t(j++)] = slot;
        }
    }
  }
  if (stats) {
    stats->visible = nvis;
    stats->intersections = total;
  }
  return f;
}

constexpr int kTilePixels = kTileSize * kTileSize;

// The tile lists visit Gaussians in depth order, i.e. scattered in memory: fetch a few ahead.
constexpr int kPrefetch = 4;
template <class T>
inline void prefetch_gaussian(const Frame<T>& f, std::int32_t g) {
  __builtin_prefetch(&f.proj[std::size_t(g)]);
  __builtin_prefetch(f.colours.data() + Index(g) * 4);
  if (f.F > 0) __builtin_prefetch(f.feat + Index(g) * f.F);
}

// Calls fn(c, value) for the D rendered channels of Gaussian g in order: RGB, the F features, depth.
template <class T, class Fn>
[[gnu::always_inline]] inline void for_each_channel(const Frame<T>& f, std::int32_t g, Fn&& fn) {
  const T* rgbz = f.colours.data() + Index(g) * 4;
  fn(0, rgbz[0]);
  fn(1, rgbz[1]);
  fn(2, rgbz[2]);
  const T* fe = f.feat + Index(g) * f.F;
  for (int k = 0; k < f.F; ++k) fn(3 + k, fe[k]);
  fn(3 + f.F, rgbz[3]);
}

// ---- Lanes: one tile row (16 pixels) as one SIMD vector -----------------------------------------------------------
// splat/lanes.h: 16 lanes as whole native vectors (one AVX-512 register per row in float, two AVX2 ones, …); the
// same code runs for float and double. Comparisons give integer masks (all ones / zero per lane) that
// lanes::select takes.
template <class T>
using Lanes = lanes::Vec<T, kTileSize>;  // [16] T
template <class T>
using Mask = lanes::MaskOf<Lanes<T>>;  // [16] integers of T's width: masks, counters, list positions
template <class T>
struct LaneTypes {
  using Int = lanes::IntOf<T>;
};

// exp per lane with Eigen's vectorised exp (≈ 1 ulp).
template <class T>
[[gnu::always_inline]] inline Lanes<T> exp_lanes(const Lanes<T>& x) {
  using A = Eigen::Array<T, kTileSize, 1>;
  A a;
  std::memcpy(a.data(), &x, sizeof(x));
  const A r = a.exp();
  return lanes::load<Lanes<T>>(r.data());
}

// Two lane layouts of a box row step. Full: lane l is column l of tile row r. Paired (boxes at most 8 wide): lanes
// 0..7 are columns s..s+7 of row r and lanes 8..15 the same columns of row r + 1, so a narrow box takes half the
// steps. Tile-row arrays are [rows, 16] row-major; p points at row r, column s (s = 0 when full).
template <bool kPair, class V, class S>
[[gnu::always_inline]] inline V load_rows(const S* p) {
  if constexpr (!kPair) {
    return lanes::load<V>(p);
  } else {
    using H = lanes::HalfOf<V>;
    return lanes::concat(lanes::load<H>(p), lanes::load<H>(p + kTileSize));
  }
}
template <bool kPair, class V, class S>
[[gnu::always_inline]] inline void store_rows(S* p, const V& v) {
  if constexpr (!kPair) {
    lanes::store(p, v);
  } else {
    lanes::store(p, lanes::lower(v));
    lanes::store(p + kTileSize, lanes::upper(v));
  }
}

// Where the lanes of one intersection's row steps fall: the box columns lo..hi of the tile, xa = ox + lo.
template <class T>
struct BoxLanes {
  Lanes<T> dx;     // mx − (xa + 0.5) − j for the lane's box column j = column − lo
  Mask<T> in_box;  // lo ≤ column ≤ hi
  int s = 0;       // first column (paired layout)
};
template <class T, bool kPair>
[[gnu::always_inline]] inline BoxLanes<T> box_lanes(const Proj<T>& P, int xa, int lo, int hi) {
  using Int = typename LaneTypes<T>::Int;
  BoxLanes<T> b;
  Mask<T> column = lanes::iota<Mask<T>>();
  if constexpr (kPair) {
    b.s = std::min(lo, kTileSize / 2);
    column = (column & Int(kTileSize / 2 - 1)) + Int(b.s);
  }
  T cols[kTileSize];
  for (int l = 0; l < kTileSize; ++l) cols[l] = T(column[l]);
  const Lanes<T> fcol = lanes::load<Lanes<T>>(cols);
  b.dx = (P.mx - (T(xa) + T(0.5))) - (fcol - T(lo));
  b.in_box = (column >= Int(lo)) & (column <= Int(hi));
  return b;
}
// The row offsets of a step: dy = my − (y + 0.5) for row y and, paired, for row y + 1 (else the same).
template <class T>
struct RowDy {
  T dy0, dy1;
  Lanes<T> lanes() const {  // per lane
    const Lanes<T> zero{};
    return lanes::select(lanes::iota<Mask<T>>() < kTileSize / 2, zero + dy0, zero + dy1);
  }
};
template <class T, bool kPair>
[[gnu::always_inline]] inline RowDy<T> row_dy(const Proj<T>& P, int y) {
  const T dy0 = P.my - (T(y) + T(0.5));
  return {dy0, kPair ? P.my - (T(y + 1) + T(0.5)) : dy0};
}

// One row step of one intersection: σ = ½ dᵀ Σ'⁻¹ d per lane (d = (dx, dy)). Gives vis = exp(−σ) and
// al = min(0.99, o·vis) where the lane is in the box, σ ≥ 0, σ ≤ σ_max and α ≥ 1/255, else al = 0. Returns false
// (and leaves al, vis unset) when no lane can pass, so the caller skips the step before the exp. Forward and
// backward call the same code with the same layout, so they make the same decisions. (The dy terms are formed in
// scalars per row, so a pixel's σ rounds the same in both layouts.)
template <class T>
[[gnu::always_inline]] inline bool row_alpha(const Proj<T>& P, const BoxLanes<T>& B, const RowDy<T>& dy, Lanes<T>& al,
                                             Lanes<T>& vis) {
  const T hca = T(0.5) * P.ca;
  const T bdy0 = P.cb * dy.dy0, cdy0 = T(0.5) * P.cc * dy.dy0 * dy.dy0;
  const T bdy1 = P.cb * dy.dy1, cdy1 = T(0.5) * P.cc * dy.dy1 * dy.dy1;
  const Lanes<T> zero{};
  const Mask<T> first = lanes::iota<Mask<T>>() < kTileSize / 2;
  const Lanes<T> bdy = lanes::select(first, zero + bdy0, zero + bdy1),
                 cdy = lanes::select(first, zero + cdy0, zero + cdy1);
  const Lanes<T> sigma = (hca * B.dx + bdy) * B.dx + cdy;
  const Mask<T> ok = B.in_box & (sigma >= T(0)) & (sigma <= P.sigma_max);
  if (!lanes::any(ok)) return false;
  vis = exp_lanes<T>(-lanes::select(sigma > zero, sigma, zero));
  const Lanes<T> a = P.op * vis;
  const Lanes<T> ac = lanes::select(a < T(kAlphaMax), a, zero + T(kAlphaMax));
  al = lanes::select(ok & (ac >= T(kAlphaMin)), ac, zero);
  return true;
}

// Forward blends in two parts: the row steps decide the weights w = αT per pixel and queue them per tile row
// (kRowQueue entries a row); the queues are drained into the channel sums one row at a time, NC channels held in
// registers over the row's entries, so a channel costs one multiply-add per entry instead of a load and a store.
// Per pixel the sums still run front to back (entries queue in list order).
constexpr int kRowQueue = 32;

// Scratch per thread of forward_tile, in T: the channel sums [D, 256], one output row [16·(D + 1) + 16], the
// queued weights [16, kRowQueue, 16] and their Gaussians [16, kRowQueue] (int32, rounded up to whole T).
template <class T>
Index forward_scratch_size(int D) {
  const Index ids = Index(kTileSize) * kRowQueue * Index(sizeof(std::int32_t)) / Index(sizeof(T));
  return Index(D) * kTilePixels + Index(kTileSize) * (D + 2) + Index(kTileSize) * kRowQueue * kTileSize + ids;
}

// acc[j·256] += Σ_q w[q] · feat[g[q]·F + j] for the NC channels j, in registers over the n entries.
template <int NC, class T>
[[gnu::always_inline]] inline void drain_channels(T* acc, const T* w, const std::int32_t* g, int n, const T* feat,
                                                  int F) {
  using V = Lanes<T>;
  V a[NC];
  for (int j = 0; j < NC; ++j) a[j] = lanes::load<V>(acc + Index(j) * kTilePixels);
  for (int q = 0; q < n; ++q) {
    const V wq = lanes::load<V>(w + q * kTileSize);
    const T* fe = feat + Index(g[q]) * F;
    for (int j = 0; j < NC; ++j) a[j] += wq * fe[j];
  }
  for (int j = 0; j < NC; ++j) lanes::store(acc + Index(j) * kTilePixels, a[j]);
}

// Forward over one tile: writes the output pixels, T_final and the last contributor (list position + 1). Each row
// step blends its 16 lanes at once under masks; per pixel the operations and their order are those of the scalar
// loop (front to back, stop before the splat that takes T to ≤ 1e-4).
template <class T>
std::int64_t forward_tile(const Frame<T>& f, const CamParams& cam, int tile, const T bg[3], T* scratch, T* out,
                          T* T_final, std::int32_t* last) {
  using V = Lanes<T>;
  using M = Mask<T>;
  using Int = typename LaneTypes<T>::Int;
  const int D = f.D, C = D + 1;
  const int ox = (tile % f.tiles_x) * kTileSize, oy = (tile / f.tiles_x) * kTileSize;
  const int tw = std::min(kTileSize, cam.width - ox), th = std::min(kTileSize, cam.height - oy);
  T* acc = scratch;                              // [D, 16, 16] channel-major
  T* rowbuf = scratch + Index(D) * kTilePixels;  // [16·C + 16] one output row, pixel-major
  T* qw = rowbuf + Index(kTileSize) * (D + 2);   // [16, kRowQueue, 16] queued weights per row
  // [16, kRowQueue] their Gaussians (untyped arena memory, used only as int32)
  std::int32_t* qg = reinterpret_cast<std::int32_t*>(qw + kTileSize * kRowQueue * kTileSize);
  int qn[kTileSize] = {};  // entries queued per row
  std::fill(acc, acc + Index(D) * kTilePixels, T(0));
  alignas(64) T Tc[kTilePixels];       // [16, 16] transmittance
  alignas(64) Int lastk[kTilePixels];  // [16, 16] last contributor (list position + 1)
  alignas(64) Int done[kTilePixels];   // [16, 16] all ones once the pixel has stopped
  std::fill(Tc, Tc + kTilePixels, T(1));
  std::fill(lastk, lastk + kTilePixels, Int(0));
  std::fill(done, done + kTilePixels, Int(0));
  const V zero{};
  const M mzero{};
  M nblend = mzero, nstop = mzero;  // per lane: blended pairs, stopped pixels (the masks subtracted)
  const int npix = tw * th;
  const std::int32_t b = f.tile_off[std::size_t(tile)], e = f.on(tile) ? f.tile_off[std::size_t(tile) + 1] : b;
  const T tmin = T(kTransmittanceMin);
  const T* rgbz = f.colours.data();
  auto drain = [&] {
    for (int r = 0; r < kTileSize; ++r) {
      const int n = qn[r];
      if (n == 0) continue;
      const T* w = qw + r * kRowQueue * kTileSize;
      const std::int32_t* g = qg + r * kRowQueue;
      T* ar = acc + r * kTileSize;
      {  // RGB and depth: 4 values per Gaussian in `colours`, channels 0, 1, 2 and D − 1
        V a0 = lanes::load<V>(ar), a1 = lanes::load<V>(ar + kTilePixels), a2 = lanes::load<V>(ar + 2 * kTilePixels);
        V a3 = lanes::load<V>(ar + Index(D - 1) * kTilePixels);
        for (int q = 0; q < n; ++q) {
          const T* c = rgbz + Index(g[q]) * 4;
          const V wq = lanes::load<V>(w + q * kTileSize);
          a0 += wq * c[0];
          a1 += wq * c[1];
          a2 += wq * c[2];
          a3 += wq * c[3];
        }
        lanes::store(ar, a0);
        lanes::store(ar + kTilePixels, a1);
        lanes::store(ar + 2 * kTilePixels, a2);
        lanes::store(ar + Index(D - 1) * kTilePixels, a3);
      }
      for (int c0 = 0; c0 < f.F; c0 += 8) {  // the features, 8 channels at a time
        T* a = ar + Index(3 + c0) * kTilePixels;
        const T* fe = f.feat + c0;
        switch (std::min(8, f.F - c0)) {
          case 1:
            drain_channels<1>(a, w, g, n, fe, f.F);
            break;
          case 2:
            drain_channels<2>(a, w, g, n, fe, f.F);
            break;
          case 3:
            drain_channels<3>(a, w, g, n, fe, f.F);
            break;
          case 4:
            drain_channels<4>(a, w, g, n, fe, f.F);
            break;
          case 5:
            drain_channels<5>(a, w, g, n, fe, f.F);
            break;
          case 6:
            drain_channels<6>(a, w, g, n, fe, f.F);
            break;
          case 7:
            drain_channels<7>(a, w, g, n, fe, f.F);
            break;
          default:
            drain_channels<8>(a, w, g, n, fe, f.F);
            break;
        }
      }
      qn[r] = 0;
    }
  };
  for (std::int32_t k = b; k < e; ++k) {
    if (k + kPrefetch < e) prefetch_gaussian(f, f.tile_list[std::size_t(k + kPrefetch)]);
    const std::int32_t g = f.tile_list[std::size_t(k)];
    const Proj<T>& P = f.proj[std::size_t(g)];
    const int xa = std::max(P.x0, ox), xb = std::min(P.x1, ox + tw - 1);
    const int ya = std::max(P.y0, oy), yb = std::min(P.y1, oy + th - 1);
    const int lo = xa - ox, hi = xb - ox;
    const M kval = mzero + Int(k - b + 1);
    M stopped = mzero;
    auto step = [&]<bool kPair>(const BoxLanes<T>& B, int y) {
      V al, vis;
      if (!row_alpha(P, B, row_dy<T, kPair>(P, y), al, vis)) return;
      const int at = (y - oy) * kTileSize + B.s;
      const V t = load_rows<kPair, V>(Tc + at);
      const M dn = load_rows<kPair, M>(done + at);
      const V nt = t * (T(1) - al);
      const M live = (al != T(0)) & ~dn;
      const M stop = live & (nt <= tmin);  // this splat is not added; the pixel is done
      const M blend = live & ~stop;
      const V w = lanes::select(blend, al * t, zero);
      store_rows<kPair>(Tc + at, lanes::select(blend, nt, t));
      store_rows<kPair>(lastk + at, lanes::select(blend, kval, load_rows<kPair, M>(lastk + at)));
      store_rows<kPair>(done + at, dn | stop);
      nblend -= blend;
      nstop -= stop;
      stopped |= stop;
      if (!lanes::any(blend)) return;
      // Queue w for its row(s); w is 0 outside `blend`, so a drained entry adds exactly 0 there (colours are
      // finite). Paired: lanes 0..7 go to columns s..s+7 of row r, lanes 8..15 to those of row r + 1.
      const int r = y - oy;
      bool full_queue = false;
      auto push = [&](int row, const V& wrow) {
        lanes::store(qw + (row * kRowQueue + qn[row]) * kTileSize, wrow);
        qg[row * kRowQueue + qn[row]] = g;
        full_queue |= ++qn[row] == kRowQueue;
      };
      if constexpr (!kPair) {
        push(r, w);
      } else {
        using H = lanes::HalfOf<V>;
        V lo = zero, hi = zero;
        std::memcpy(reinterpret_cast<T*>(&lo) + B.s, &w, sizeof(H));
        std::memcpy(reinterpret_cast<T*>(&hi) + B.s, reinterpret_cast<const T*>(&w) + kTileSize / 2, sizeof(H));
        push(r, lo);
        push(r + 1, hi);
      }
      if (full_queue) drain();
    };
    const BoxLanes<T> full = box_lanes<T, false>(P, xa, lo, hi);
    int y = ya;
    if (hi - lo < kTileSize / 2) {
      const BoxLanes<T> pair = box_lanes<T, true>(P, xa, lo, hi);
      for (; y < yb; y += 2) step.template operator()<true>(pair, y);
    }
    for (; y <= yb; ++y) step.template operator()<false>(full, y);
    if (lanes::any(stopped) && int(lanes::sum(nstop)) >= npix) break;
  }
  drain();
  for (int y = 0; y < th; ++y) {
    const Index pix0 = Index(oy + y) * cam.width + ox;
    // A full row: channel vectors transposed in blocks of 16 into pixel-major runs. Output channel c of the row.
    auto channel = [&](int c, const V& tf) {
      const V a = c < D ? lanes::load<V>(acc + Index(c) * kTilePixels + y * kTileSize) : zero;
      return c < 3 ? a + tf * bg[c] : c == D ? T(1) - tf : a;
    };
    if (tw == kTileSize && C >= kTileSize) {  // whole blocks straight into the output, the rest per pixel
      const V tf = lanes::load<V>(Tc + y * kTileSize);
      T* o = out + pix0 * C;
      const int full = C / kTileSize;
      for (int blk = 0; blk < full; ++blk) {
        V m[kTileSize];
        for (int q = 0; q < kTileSize; ++q) m[q] = channel(blk * kTileSize + q, tf);
        lanes::transpose(m);
        for (int x = 0; x < kTileSize; ++x) lanes::store(o + x * C + blk * kTileSize, m[x]);
      }
      for (int c = full * kTileSize; c < C; ++c) {
        const V v = channel(c, tf);
        for (int x = 0; x < kTileSize; ++x) o[x * C + c] = v[x];
      }
      std::memcpy(T_final + pix0, Tc + y * kTileSize, sizeof(T) * kTileSize);
      for (int x = 0; x < kTileSize; ++x) last[pix0 + x] = std::int32_t(lastk[y * kTileSize + x]);
      continue;
    }
    if (tw == kTileSize) {  // fewer than 16 channels: one block through rowbuf
      const V tf = lanes::load<V>(Tc + y * kTileSize);
      // The last block writes 16 values per pixel, past the pixel's C into the next one's first channels, so it
      // goes first and the others overwrite those (rowbuf has 16 values of slack for the last pixel).
      for (int blk = (C - 1) / kTileSize; blk >= 0; --blk) {
        V m[kTileSize];
        for (int q = 0; q < kTileSize; ++q) m[q] = channel(blk * kTileSize + q, tf);
        lanes::transpose(m);
        for (int x = 0; x < kTileSize; ++x) lanes::store(rowbuf + x * C + blk * kTileSize, m[x]);
      }
      std::memcpy(out + pix0 * C, rowbuf, sizeof(T) * kTileSize * std::size_t(C));
      std::memcpy(T_final + pix0, Tc + y * kTileSize, sizeof(T) * kTileSize);
      for (int x = 0; x < kTileSize; ++x) last[pix0 + x] = std::int32_t(lastk[y * kTileSize + x]);
      continue;
    }
    for (int x = 0; x < tw; ++x) {
      const int lp = y * kTileSize + x;
      const Index pix = pix0 + x;
      T* o = out + pix * C;
      for (int c = 0; c < D; ++c) o[c] = acc[Index(c) * kTilePixels + lp];
      for (int c = 0; c < 3; ++c) o[c] += Tc[lp] * bg[c];
      o[D] = T(1) - Tc[lp];
      T_final[pix] = Tc[lp];
      last[pix] = std::int32_t(lastk[lp]);
    }
  }
  return std::int64_t(lanes::sum(nblend));
}

// Σ_c G_c c_gc per lane of a row step (G at `at`, [D, 256] channel-major), in four running sums (one chain of D
// multiply-adds would wait on each one's latency). Paired steps work on the two 8-lane half rows (r and r + 1)
// separately, so no channel needs a shuffle, and join them once.
template <bool kPair, class T>
[[gnu::always_inline]] inline Lanes<T> dot_channels(const Frame<T>& f, std::int32_t g, const T* G, int at) {
  using V = Lanes<T>;
  using W = std::conditional_t<kPair, lanes::HalfOf<V>, V>;
  constexpr int kRows = kPair ? 2 : 1;
  W acc[kRows][4] = {};
  const T* Gat = G + at;
  auto add = [&](int j, Index c, T cv) {
    acc[0][j] += lanes::load<W>(Gat + c * kTilePixels) * cv;
    if constexpr (kPair) acc[1][j] += lanes::load<W>(Gat + c * kTilePixels + kTileSize) * cv;
  };
  const T* cz = f.colours.data() + Index(g) * 4;
  add(0, 0, cz[0]);
  add(1, 1, cz[1]);
  add(2, 2, cz[2]);
  add(3, f.D - 1, cz[3]);
  const T* fe = f.feat + Index(g) * f.F;
  int c = 0;
  for (; c + 4 <= f.F; c += 4)
    for (int j = 0; j < 4; ++j) add(j, 3 + c + j, fe[c + j]);
  for (; c < f.F; ++c) add(c & 3, 3 + c, fe[c]);
  const W s0 = (acc[0][0] + acc[0][1]) + (acc[0][2] + acc[0][3]);
  if constexpr (!kPair) {
    return s0;
  } else {
    const W s1 = (acc[1][0] + acc[1][1]) + (acc[1][2] + acc[1][3]);
    return lanes::concat(s0, s1);
  }
}

// Gradient slot per intersection: dmx, dmy, dca, dcb, dcc, dop, dcol[D].
constexpr int kSlotGeom = 6;

// Scratch per thread of backward_tile, in T: G [D, 256] and one input row of dL/dout [16·(D + 1) + 16].
inline Index backward_scratch_size(int D) { return Index(D) * kTilePixels + Index(kTileSize) * (D + 2); }

// Backward over one tile: writes every slot of the tile's intersections, back to front per pixel. With the suffix
// sums S_c = Σ_{j>i} c_j w_j, dL/dα_i = gbg/(1 − α_i) + Σ_c G_c (c_ic T_i − S_c/(1 − α_i)); since G is fixed per
// pixel, only Q = Σ_c G_c S_c is kept (Q += w_i (G·c_i) after splat i), so per channel a step costs one dot-product
// term and one dcol term. Each row step runs its 16 lanes at once under masks; each slot entry is summed per lane
// over the steps, then over the lanes in a fixed order (deterministic).
template <class T>
void backward_tile(const Frame<T>& f, const CamParams& cam, int tile, const T bg[3], bool detach, const T* dL_dout,
                   const T* T_final, const std::int32_t* last, T* scratch, T* slots) {
  using V = Lanes<T>;
  using M = Mask<T>;
  using Int = typename LaneTypes<T>::Int;
  const int D = f.D, C = D + 1, SW = kSlotGeom + D;
  const int ox = (tile % f.tiles_x) * kTileSize, oy = (tile / f.tiles_x) * kTileSize;
  const int tw = std::min(kTileSize, cam.width - ox), th = std::min(kTileSize, cam.height - oy);
  T* G = scratch;                          // [D, 16, 16] dL/d(rendered channel)
  T* rowbuf = G + Index(D) * kTilePixels;  // [16·C + 16] one row of dL/dout, pixel-major
  alignas(64) T Tc[kTilePixels];           // [16, 16] transmittance after the current splat
  alignas(64) T gbg[kTilePixels];          // [16, 16] (dL/dalpha − Σ G_c bg_c)·T_final
  alignas(64) T Q[kTilePixels];            // [16, 16] Σ_c G_c S_c
  alignas(64) Int lastk[kTilePixels];      // [16, 16]
  std::fill(Tc, Tc + kTilePixels, T(1));
  std::fill(gbg, gbg + kTilePixels, T(0));
  std::fill(Q, Q + kTilePixels, T(0));
  std::fill(lastk, lastk + kTilePixels, Int(0));
  std::fill(G, G + Index(D) * kTilePixels, T(0));
  std::int32_t max_last = 0;
  const V zero{};
  for (int y = 0; y < th; ++y) {
    const Index pix0 = Index(oy + y) * cam.width + ox;
    if (tw == kTileSize) {  // a full row: pixel-major runs transposed in blocks of 16 into channel vectors
      const V tf = lanes::load<V>(T_final + pix0);
      V gb = zero;  // Σ_c G_c bg_c
      auto take = [&](int c, const V& v) {
        if (c < D) lanes::store(G + Index(c) * kTilePixels + y * kTileSize, v);
        if (c < 3) gb += v * bg[c];
        if (c == D) lanes::store(gbg + y * kTileSize, (v - gb) * tf);
      };
      const T* src = dL_dout + pix0 * C;
      // Whole blocks straight from dL/dout; fewer than 16 channels go through rowbuf (16 values of slack for the
      // last pixel); the rest of the channels per pixel.
      const int full = C < kTileSize ? 1 : C / kTileSize;
      if (C < kTileSize) {
        std::memcpy(rowbuf, src, sizeof(T) * kTileSize * std::size_t(C));
        src = rowbuf;
      }
      for (int blk = 0; blk < full; ++blk) {
        V m[kTileSize];
        for (int x = 0; x < kTileSize; ++x) m[x] = lanes::load<V>(src + x * C + blk * kTileSize);
        lanes::transpose(m);
        for (int q = 0; q < kTileSize && blk * kTileSize + q < C; ++q) take(blk * kTileSize + q, m[q]);
      }
      for (int c = full * kTileSize; c < C; ++c) {
        T v[kTileSize];
        for (int x = 0; x < kTileSize; ++x) v[x] = src[x * C + c];
        take(c, lanes::load<V>(v));
      }
      lanes::store(Tc + y * kTileSize, tf);
      for (int x = 0; x < kTileSize; ++x) {
        lastk[y * kTileSize + x] = Int(last[pix0 + x]);
        max_last = std::max(max_last, last[pix0 + x]);
      }
      continue;
    }
    for (int x = 0; x < tw; ++x) {
      const int lp = y * kTileSize + x;
      const Index pix = Index(oy + y) * cam.width + (ox + x);
      const T* g = dL_dout + pix * C;
      for (int c = 0; c < D; ++c) G[Index(c) * kTilePixels + lp] = g[c];
      Tc[lp] = T_final[pix];
      lastk[lp] = Int(last[pix]);
      max_last = std::max(max_last, last[pix]);
      gbg[lp] = (g[D] - (g[0] * bg[0] + g[1] * bg[1] + g[2] * bg[2])) * T_final[pix];
    }
  }
  const std::int32_t b = f.tile_off[std::size_t(tile)], e = f.tile_off[std::size_t(tile) + 1];
  const T amax = T(kAlphaMax);
  // Entries behind every pixel's last contributor get zero slots and are not visited.
  for (std::int32_t k = b + max_last; k < e; ++k) std::fill(slots + Index(k) * SW, slots + Index(k + 1) * SW, T(0));
  for (std::int32_t k = b + max_last - 1; k >= b; --k) {
    if (k - kPrefetch >= b) prefetch_gaussian(f, f.tile_list[std::size_t(k - kPrefetch)]);
    const std::int32_t g = f.tile_list[std::size_t(k)];
    const Int kk = Int(k - b);
    const Proj<T>& P = f.proj[std::size_t(g)];
    const int xa = std::max(P.x0, ox), xb = std::min(P.x1, ox + tw - 1);
    const int ya = std::max(P.y0, oy), yb = std::min(P.y1, oy + th - 1);
    const int lo = xa - ox, hi = xb - ox;
    V gmx = zero, gmy = zero, gca = zero, gcb = zero, gcc = zero, gop = zero;
    // The steps' weights, for dcol after the loop: G is fixed, so dcol_c = Σ_steps Σ_lanes w ⊙ G_c needs no
    // running sums in memory. Paired steps come first (at most 8), then full ones (at most 16).
    using H = lanes::HalfOf<V>;
    alignas(64) V ws[kTileSize];                   // full steps
    alignas(64) H wlo[kTileSize], whi[kTileSize];  // paired steps: row r and row r + 1
    int ats[kTileSize];
    int nsteps = 0, npaired = 0;
    auto step = [&]<bool kPair>(const BoxLanes<T>& B, int y) {
      const RowDy<T> rdy = row_dy<T, kPair>(P, y);
      V al, vis;
      if (!row_alpha(P, B, rdy, al, vis)) return;
      const V dy = rdy.lanes();
      const int at = (y - oy) * kTileSize + B.s;
      const M act = (al != T(0)) & (load_rows<kPair, M>(lastk + at) > kk);
      if (!lanes::any(act)) return;  // nothing of this step is blended behind this splat
      const V ra = T(1) / (T(1) - al);
      const V t = load_rows<kPair, V>(Tc + at);
      const V Ti = t * ra;
      const V w = lanes::select(act, al * Ti, zero);
      if constexpr (kPair) {
        wlo[nsteps] = lanes::lower(w);
        whi[nsteps] = lanes::upper(w);
      } else {
        ws[nsteps] = w;
      }
      ats[nsteps++] = at;
      npaired += kPair;
      const V gdotc = dot_channels<kPair>(f, g, G, at);
      const V q = load_rows<kPair, V>(Q + at);
      const V dLda = load_rows<kPair, V>(gbg + at) * ra + (Ti * gdotc - q * ra);
      store_rows<kPair>(Q + at, lanes::select(act, q + w * gdotc, q));
      store_rows<kPair>(Tc + at, lanes::select(act, Ti, t));
      if (detach) return;
      const M geo = act & (P.op * vis < amax);  // the 0.99 clamp has zero gradient
      const V dx = B.dx;
      const V dsig = -dLda * al;
      gop = lanes::select(geo, gop + dLda * vis, gop);
      gmx = lanes::select(geo, gmx + dsig * (P.ca * dx + P.cb * dy), gmx);
      gmy = lanes::select(geo, gmy + dsig * (P.cb * dx + P.cc * dy), gmy);
      gca = lanes::select(geo, gca + T(0.5) * dsig * dx * dx, gca);
      gcb = lanes::select(geo, gcb + dsig * dx * dy, gcb);  // b is one scalar: dσ/db = dx·dy
      gcc = lanes::select(geo, gcc + T(0.5) * dsig * dy * dy, gcc);
    };
    const BoxLanes<T> full = box_lanes<T, false>(P, xa, lo, hi);
    int y = ya;
    if (hi - lo < kTileSize / 2) {
      const BoxLanes<T> pair = box_lanes<T, true>(P, xa, lo, hi);
      for (; y < yb; y += 2) step.template operator()<true>(pair, y);
    }
    for (; y <= yb; ++y) step.template operator()<false>(full, y);
    T* sl = slots + Index(k) * SW;
    if (nsteps == 0) {
      std::fill(sl, sl + SW, T(0));
      continue;
    }
    sl[0] = lanes::sum(gmx);
    sl[1] = lanes::sum(gmy);
    sl[2] = lanes::sum(gca);
    sl[3] = lanes::sum(gcb);
    sl[4] = lanes::sum(gcc);
    sl[5] = lanes::sum(gop);
    // dcol: per lane over the steps in order (w is 0 outside `act`), then over the lanes as lanes::sum does; in
    // blocks of 16 channels the 16 lane sums are one transpose and four levels of vector adds.
    auto dcol = [&](int c) {  // paired steps on their two half rows (no shuffle per step), joined once
      const T* Gc = G + Index(c) * kTilePixels;
      H lo{}, hi{};
      for (int q = 0; q < npaired; ++q) {
        lo += wlo[q] * lanes::load<H>(Gc + ats[q]);
        hi += whi[q] * lanes::load<H>(Gc + ats[q] + kTileSize);
      }
      V d = lanes::concat(lo, hi);
      for (int q = npaired; q < nsteps; ++q) d += ws[q] * lanes::load<V>(Gc + ats[q]);
      return d;
    };
    int c = 0;
    for (; c + kTileSize <= D; c += kTileSize) {
      V m[kTileSize];
      for (int j = 0; j < kTileSize; ++j) m[j] = dcol(c + j);
      lanes::transpose(m);  // m[l] = lane l of the 16 channels
      for (int j = 0; j < 8; ++j) m[j] += m[j + 8];
      for (int j = 0; j < 4; ++j) m[j] += m[j + 4];
      for (int j = 0; j < 2; ++j) m[j] += m[j + 2];
      lanes::store(sl + kSlotGeom + c, V(m[0] + m[1]));
    }
    for (; c < D; ++c) sl[kSlotGeom + c] = lanes::sum(dcol(c));
  }
}

// Camera gradient partial: dL/dR (effective, 9) and dL/dt (3).
struct CamGrad {
  double v[12] = {0};
  CamGrad& operator+=(const CamGrad& o) {
    for (int k = 0; k < 12; ++k) v[k] += o.v[k];
    return *this;
  }
};

template <class T>
class RasterizeCtx final : public ad::BackwardCtx<T> {
 public:
  RasterizeCtx(const std::array<int, 7>& ids, const CamParams& cam, const RasterizeOptions& opt, int degree, int K,
               int F, std::span<T> T_final, std::span<std::int32_t> last, const Frame<T>& f)
      : ids_(ids), cam_(cam), opt_(opt), degree_(degree), K_(K), F_(F), T_final_(T_final), last_(last), frame_(f) {}
  void backward(ad::Tape<T>& tape, int out) override;
  const char* name() const override { return "splat::rasterize"; }

 private:
  std::array<int, 7> ids_;  // means, log_scales, quats, opacity_logits, sh, features, pose_delta (−1: absent)
  CamParams cam_;
  RasterizeOptions opt_;
  int degree_, K_, F_;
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
  const Inputs<T> in = inputs_from_tape(tape, ids_, degree_, K_, F_);
  const int D = in.D;
  const Frame<T>& f = frame_;  // the forward's projection and tile lists (inputs are unchanged since)
  const M3<T> Rc = cam_.R.template cast<T>();
  const V3<T> tc = cam_.t.template cast<T>(), center = cam_.center.template cast<T>();
  // Per-tile backward into per-intersection slots (each slot written by one tile: deterministic).
  const int SW = kSlotGeom + D;
  const Index nisect = Index(f.tile_list.size());
  std::span<T> slots = arena_array<T>(tape, nisect * SW);
  const int nthreads = std::max(1, omp_get_max_threads());
  const Index scratch_size = backward_scratch_size(D);
  std::span<T> scratch = arena_array<T>(tape, scratch_size * nthreads);
  const T bg[3] = {T(opt_.background[0]), T(opt_.background[1]), T(opt_.background[2])};
  const int ntiles = f.tiles_x * f.tiles_y;
  const bool detach = opt_.detach_geometry;
#pragma omp parallel for schedule(dynamic, 1) if (ntiles > 1 && nthreads > 1)
  for (int t = 0; t < ntiles; ++t) {
    T* sc = scratch.data() + scratch_size * omp_get_thread_num();
    backward_tile(f, cam_, t, bg, detach, dout.data(), T_final_.data(), last_.data(), sc, slots.data());
  }
  // Per Gaussian: sum its slots in tile order, then the projection VJP.
  ad::TensorRef<T> g_means, g_ls, g_q, g_op, g_sh, g_feat, g_delta;
  if (!detach) {
    g_means = tape.grad_acc(ids_[0]);
    g_ls = tape.grad_acc(ids_[1]);
    g_q = tape.grad_acc(ids_[2]);
    g_op = tape.grad_acc(ids_[3]);
    if (ids_[6] >= 0) g_delta = tape.grad_acc(ids_[6]);
  }
  g_sh = tape.grad_acc(ids_[4]);
  if (ids_[5] >= 0) g_feat = tape.grad_acc(ids_[5]);
  // Inputs that need no gradient (constants, e.g. fixed positions) get a scratch buffer, so the VJP below writes
  // unconditionally; the features' buffer is only written when present.
  const Index K3 = Index(K_) * 3;
  auto or_scratch = [&](ad::TensorRef<T>& g, Index cols) {
    if (g.empty()) g = tape.alloc_zero(ad::Shape{in.n, cols});
  };
  if (!detach) {
    or_scratch(g_means, 3);
    or_scratch(g_ls, 3);
    or_scratch(g_q, 4);
    or_scratch(g_op, 1);
  }
  or_scratch(g_sh, K3);
  const Index nvis = Index(f.vis.size());
  constexpr Index kBlock = 256;
  const Index nblocks = (nvis + kBlock - 1) / kBlock;
  std::span<CamGrad> cam_parts = arena_array<CamGrad>(tape, std::max<Index>(nblocks, 1));
  const bool want_cam = !g_delta.empty();
  const T fx = T(cam_.fx), fy = T(cam_.fy);
  const int nb = sh_coeffs(degree_);
#pragma omp parallel for schedule(dynamic, 4) if (nblocks > 1 && nthreads > 1)
  for (Index blk = 0; blk < nblocks; ++blk) {
    CamGrad cg;
    T sums[kSlotGeom + 256];
    for (Index kv = blk * kBlock; kv < std::min(nvis, (blk + 1) * kBlock); ++kv) {
      const Index i = f.vis[std::size_t(kv)];
      std::fill(sums, sums + SW, T(0));
      for (std::int32_t j = f.g_off[std::size_t(kv)]; j < f.g_off[std::size_t(kv) + 1]; ++j) {
        const T* sl = slots.data() + Index(f.g_slots[std::size_t(j)]) * SW;
        for (int c = 0; c < SW; ++c) sums[c] += sl[c];
      }
      Proj<T> P;
      T rgbz[4];
      ProjWork<T> w;
      project_one(in, cam_, Rc, tc, center, opt_.antialiased, i, P, rgbz, w);
      const T* dcol = sums + kSlotGeom;
      // Colour: clamp max(0, ·), SH coefficients, direction.
      T g_rgb[3];
      for (int c = 0; c < 3; ++c) g_rgb[c] = w.rgb_raw[c] > T(0) ? dcol[c] : T(0);
      T* gsh = g_sh.data() + Index(K_) * 3 * i;
      for (int k = 0; k < nb; ++k)
        for (int c = 0; c < 3; ++c) gsh[3 * k + c] += w.basis[k] * g_rgb[c];
      if (!g_feat.empty())
        for (int fi = 0; fi < F_; ++fi) g_feat[Index(F_) * i + fi] += dcol[3 + fi];
      if (detach) continue;
      V3<T> g_m = V3<T>::Zero(), g_p = V3<T>::Zero(), g_center = V3<T>::Zero();
      if (nb > 1) {  // dL/ddir = Σ_k (Σ_c g_c sh_kc) ∇b_k; d dir/dv = (I − dir dirᵀ)/|v|
        T basis[16], db[48];
        sh_basis<T>(degree_, w.dir.x(), w.dir.y(), w.dir.z(), basis, db);
        const T* shi = in.sh + Index(K_) * 3 * i;
        V3<T> g_dir = V3<T>::Zero();
        for (int k = 1; k < nb; ++k) {
          const T gk = g_rgb[0] * shi[3 * k] + g_rgb[1] * shi[3 * k + 1] + g_rgb[2] * shi[3 * k + 2];
          g_dir += gk * V3<T>(db[3 * k], db[3 * k + 1], db[3 * k + 2]);
        }
        const T vn = w.vdir.norm();
        if (vn > T(0)) {
          const V3<T> g_v = (g_dir - w.dir * w.dir.dot(g_dir)) / vn;
          g_m += g_v;
          g_center -= g_v;
        }
      }
      g_p.z() += dcol[3 + F_];  // depth channel
      // Opacity: o = sigmoid(l)·comp.
      const T dop = sums[5];
      g_op[i] += dop * w.comp * w.sig * (T(1) - w.sig);
      const T g_comp = dop * w.sig;
      // Conic → Σ': dL/dΣ' = −Q Gq Q (matrix form; Gq holds dL/db / 2 off the diagonal).
      Eigen::Matrix<T, 2, 2> Q, Gq;
      Q << P.ca, P.cb, P.cb, P.cc;
      Gq << sums[2], T(0.5) * sums[3], T(0.5) * sums[3], sums[4];
      Eigen::Matrix<T, 2, 2> G2 = -Q * Gq * Q;
      if (opt_.antialiased && w.comp > T(0)) {  // d comp = comp/2 (tr(M0⁻¹ dΣ') − tr(Σ'⁻¹ dΣ'))
        Eigen::Matrix<T, 2, 2> M0inv;
        M0inv << w.C0 / w.det0, -w.B / w.det0, -w.B / w.det0, w.A0 / w.det0;
        G2 += g_comp * w.comp * T(0.5) * (M0inv - Q);
      }
      // mean2d = (fx x/z + cx, fy y/z + cy).
      const T z = w.z, z2 = z * z;
      g_p.x() += sums[0] * fx / z;
      g_p.y() += sums[1] * fy / z;
      g_p.z() += -sums[0] * fx * w.p.x() / z2 - sums[1] * fy * w.p.y() / z2;
      // Σ' = J Sc Jᵀ + εI: dL/dSc = Jᵀ G2 J, dL/dJ = 2 G2 J Sc.
      const M3<T> G_Sc = w.J.transpose() * G2 * w.J;
      const Eigen::Matrix<T, 2, 3> G_J = T(2) * G2 * w.J * w.Sc;
      g_p.z() += -G_J(0, 0) * fx / z2 - G_J(1, 1) * fy / z2;
      if (!w.clamp_x) {
        g_p.x() += -G_J(0, 2) * fx / z2;
        g_p.z() += G_J(0, 2) * T(2) * fx * w.p.x() / (z2 * z);
      } else {
        g_p.z() += G_J(0, 2) * fx * w.ux / z2;
      }
      if (!w.clamp_y) {
        g_p.y() += -G_J(1, 2) * fy / z2;
        g_p.z() += G_J(1, 2) * T(2) * fy * w.p.y() / (z2 * z);
      } else {
        g_p.z() += G_J(1, 2) * fy * w.uy / z2;
      }
      // Sc = R Σ Rᵀ; Σ = M Mᵀ, M = R_q diag(s).
      const M3<T> G_Sig = Rc.transpose() * G_Sc * Rc;
      const M3<T> G_M = T(2) * G_Sig * w.M;
      const M3<T> G_Rq = G_M * w.s.asDiagonal();
      for (int j = 0; j < 3; ++j) {
        const T gs = G_M.col(j).dot(w.Rq.col(j));
        g_ls[3 * i + j] += gs * w.s[j];
      }
      {
        const T* q = in.quats + 4 * i;
        const T qw = q[0] / w.qnorm, qx = q[1] / w.qnorm, qy = q[2] / w.qnorm, qz = q[3] / w.qnorm;
        const M3<T>& G = G_Rq;
        const T gw = T(2) * (-qz * G(0, 1) + qy * G(0, 2) + qz * G(1, 0) - qx * G(1, 2) - qy * G(2, 0) + qx * G(2, 1));
        const T gx = T(2) * (qy * G(0, 1) + qz * G(0, 2) + qy * G(1, 0) - T(2) * qx * G(1, 1) - qw * G(1, 2) +
                             qz * G(2, 0) + qw * G(2, 1) - T(2) * qx * G(2, 2));
        const T gy = T(2) * (-T(2) * qy * G(0, 0) + qx * G(0, 1) + qw * G(0, 2) + qx * G(1, 0) + qz * G(1, 2) -
                             qw * G(2, 0) + qz * G(2, 1) - T(2) * qy * G(2, 2));
        const T gz = T(2) * (-T(2) * qz * G(0, 0) - qw * G(0, 1) + qx * G(0, 2) + qw * G(1, 0) - T(2) * qz * G(1, 1) +
                             qy * G(1, 2) + qx * G(2, 0) + qy * G(2, 1));
        const T dot = qw * gw + qx * gx + qy * gy + qz * gz;  // normalisation: (g − q̂(q̂·g))/|q|
        g_q[4 * i] += (gw - qw * dot) / w.qnorm;
        g_q[4 * i + 1] += (gx - qx * dot) / w.qnorm;
        g_q[4 * i + 2] += (gy - qy * dot) / w.qnorm;
        g_q[4 * i + 3] += (gz - qz * dot) / w.qnorm;
      }
      // p = R m + t.
      g_m += Rc.transpose() * g_p;
      for (int k = 0; k < 3; ++k) g_means[3 * i + k] += g_m[k];
      if (want_cam) {  // dL/dR += 2 G_Sc R Σ + g_p mᵀ − t g_cᵀ; dL/dt += g_p − R g_c
        const M3<T> G_R = T(2) * G_Sc * Rc * w.Sig + g_p * w.m.transpose() - tc * g_center.transpose();
        const V3<T> G_t = g_p - Rc * g_center;
        for (int r = 0; r < 3; ++r)
          for (int c = 0; c < 3; ++c) cg.v[3 * r + c] += double(G_R(r, c));
        for (int r = 0; r < 3; ++r) cg.v[9 + r] += double(G_t[r]);
      }
    }
    cam_parts[std::size_t(blk)] = cg;
  }
  if (want_cam) {
    CamGrad total;
    for (Index blk = 0; blk < nblocks; ++blk) total += cam_parts[std::size_t(blk)];
    Mat3d G_R;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) G_R(r, c) = total.v[3 * r + c];
    const Vec3d G_t(total.v[9], total.v[10], total.v[11]);
    // R = Rd R0, t = Rd t0 + J_l ρ. dL/dρ = J_lᵀ G_t; dL/dφ = J_lᵀ ω + Dᵀ G_t, with ω the left-perturbation
    // gradient of Rd: A = (G_R R0ᵀ + G_t t0ᵀ) Rdᵀ, ω = (A21 − A12, A02 − A20, A10 − A01).
    const Mat3d A = (G_R * cam_.R0.transpose() + G_t * cam_.t0.transpose()) * cam_.Rd.transpose();
    const Vec3d omega(A(2, 1) - A(1, 2), A(0, 2) - A(2, 0), A(1, 0) - A(0, 1));
    const Vec3d g_rho = cam_.J_l.transpose() * G_t;
    const Vec3d g_phi = cam_.J_l.transpose() * omega + cam_.D.transpose() * G_t;
    for (int k = 0; k < 3; ++k) {
      g_delta[k] += T(g_rho[k]);
      g_delta[3 + k] += T(g_phi[k]);
    }
  }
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
  double dv[6];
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
  const CamParams cam = make_cam(camera, has_delta ? dv : nullptr);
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
  if (!opt.active.empty()) {  // the tiles some active Gaussian touches
    const int nt = f.tiles_x * f.tiles_y;
    f.tile_on = arena_array<std::uint8_t>(tape, nt);
    for (int t = 0; t < nt; ++t) {
      std::uint8_t on = 0;
      for (std::int32_t k = f.tile_off[std::size_t(t)]; k < f.tile_off[std::size_t(t) + 1] && !on; ++k)
        on = opt.active[std::size_t(f.tile_list[std::size_t(k)])] != 0;
      f.tile_on[std::size_t(t)] = on;
    }
  }

  const int H = camera.height, W = camera.width, C = in.D + 1;
  ad::TensorRef<T> out = tape.alloc(ad::Shape{H, W, C});
  std::span<T> T_final = arena_array<T>(tape, Index(H) * W);
  std::span<std::int32_t> last = arena_array<std::int32_t>(tape, Index(H) * W);
  const int nthreads = std::max(1, omp_get_max_threads());
  const Index scratch_size = forward_scratch_size<T>(in.D);
  std::span<T> scratch = arena_array<T>(tape, scratch_size * nthreads);
  const T bg[3] = {T(opt.background[0]), T(opt.background[1]), T(opt.background[2])};
  const int ntiles = f.tiles_x * f.tiles_y;
  std::int64_t pairs = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : pairs) if (ntiles > 1 && nthreads > 1)
  for (int t = 0; t < ntiles; ++t) {
    T* sc = scratch.data() + scratch_size * omp_get_thread_num();
    pairs += forward_tile(f, cam, t, bg, sc, out.data(), T_final.data(), last.data());
  }
  if (stats) stats->pairs = pairs;

  ad::Var<T> inputs_arr[7] = {g.means, g.log_scales, g.quats, g.opacity_logits, g.sh};
  int ni = 5;
  if (g.features.valid()) inputs_arr[ni++] = g.features;
  if (has_delta) inputs_arr[ni++] = pose_delta;
  ad::Var<T> result = tape.template record_n<RasterizeCtx<T>>(
      out, std::span<const ad::Var<T>>(inputs_arr, std::size_t(ni)), ids, cam, opt, degree, K, F, T_final, last, f);
  return result;
}

template ad::Var<float> rasterize(const GaussianVars<float>&, const geom::Camera&, const ad::Var<float>&,
                                  const RasterizeOptions&, RasterizeStats*);
template ad::Var<double> rasterize(const GaussianVars<double>&, const geom::Camera&, const ad::Var<double>&,
                                   const RasterizeOptions&, RasterizeStats*);

}  // namespace mvhr::splat
