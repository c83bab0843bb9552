#include <omp.h>

#include <algorithm>
#include <cstring>

#include "splat/blend.h"
#include "splat/blend_lanes.h"

namespace mvhr::splat::detail {

namespace {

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
// loop (front to back, stop before the splat that takes T to ≤ 1e-4). The list is blended from its start to `end`.
template <class T>
std::int64_t forward_tile(const Frame<T>& f, const CamParams& cam, int tile, std::int32_t end, const T bg[3],
                          T* scratch, T* out, T* T_final, std::int32_t* last) {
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
  const std::int32_t b = f.tile_off[std::size_t(tile)], e = std::clamp(end, b, f.tile_off[std::size_t(tile) + 1]);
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

}  // namespace

template <class T>
std::int64_t blend_forward(ad::Tape<T>& tape, const Frame<T>& f, const CamParams& cam,
                           std::span<const std::int32_t> tile_end, const T bg[3], T* out, T* T_final,
                           std::int32_t* last) {
  const int nthreads = std::max(1, omp_get_max_threads());
  const Index scratch_size = forward_scratch_size<T>(f.D);
  std::span<T> scratch = arena_array<T>(tape, scratch_size * nthreads);
  const int ntiles = f.tiles_x * f.tiles_y;
  std::int64_t pairs = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : pairs) if (ntiles > 1 && nthreads > 1)
  for (int t = 0; t < ntiles; ++t) {
    T* sc = scratch.data() + scratch_size * omp_get_thread_num();
    const std::int32_t end = tile_end.empty() ? f.tile_off[std::size_t(t) + 1] : tile_end[std::size_t(t)];
    pairs += forward_tile(f, cam, t, end, bg, sc, out, T_final, last);
  }
  return pairs;
}

#define MVHR_INSTANTIATE(T)                                                                                           \
  template std::int64_t blend_forward(ad::Tape<T>&, const Frame<T>&, const CamParams&, std::span<const std::int32_t>, \
                                      const T[3], T*, T*, std::int32_t*);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::splat::detail
