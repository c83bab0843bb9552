#include <omp.h>

#include <algorithm>
#include <cstring>
#include <type_traits>

#include "splat/blend.h"
#include "splat/blend_lanes.h"

namespace mvhr::splat::detail {

namespace {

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

}  // namespace

template <class T>
std::span<T> blend_backward(ad::Tape<T>& tape, const Frame<T>& f, const CamParams& cam, const T bg[3], bool detach,
                            const T* dL_dout, const T* T_final, const std::int32_t* last) {
  // Per-tile backward into per-intersection slots (each slot written by one tile: deterministic).
  const int SW = kSlotGeom + f.D;
  const Index nisect = Index(f.tile_list.size());
  std::span<T> slots = arena_array<T>(tape, nisect * SW);
  const int nthreads = std::max(1, omp_get_max_threads());
  const Index scratch_size = backward_scratch_size(f.D);
  std::span<T> scratch = arena_array<T>(tape, scratch_size * nthreads);
  const int ntiles = f.tiles_x * f.tiles_y;
#pragma omp parallel for schedule(dynamic, 1) if (ntiles > 1 && nthreads > 1)
  for (int t = 0; t < ntiles; ++t) {
    T* sc = scratch.data() + scratch_size * omp_get_thread_num();
    backward_tile(f, cam, t, bg, detach, dL_dout, T_final, last, sc, slots.data());
  }
  return slots;
}

#define MVHR_INSTANTIATE(T)                                                                                         \
  template std::span<T> blend_backward(ad::Tape<T>&, const Frame<T>&, const CamParams&, const T[3], bool, const T*, \
                                       const T*, const std::int32_t*);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::splat::detail
