#include "splat/binning.h"

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <type_traits>
#include <utility>

namespace mvhr::splat::detail {

namespace {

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

}  // namespace

template <class T>
void bin_gaussians(ad::Tape<T>& tape, Frame<T>& f, RasterizeStats* stats) {
  const Index nproj = Index(f.proj.size());
  const Index ntiles = Index(f.tiles_x) * f.tiles_y;
  const Proj<T>* proj = f.proj.data();
  // Visible Gaussians in (depth, index) order.
  Index nvis = 0;
  for (Index i = 0; i < nproj; ++i) nvis += proj[i].x0 <= proj[i].x1;
  f.vis = arena_array<std::int32_t>(tape, nvis);
  {
    Index k = 0;
    for (Index i = 0; i < nproj; ++i)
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
}

template <class T>
std::span<std::int32_t> active_tile_ends(ad::Tape<T>& tape, const Frame<T>& f, std::span<const std::uint8_t> active,
                                         bool after_last) {
  const int nt = f.tiles_x * f.tiles_y;
  std::span<std::int32_t> end = arena_array<std::int32_t>(tape, nt);
  for (int t = 0; t < nt; ++t) {
    const std::int32_t b = f.tile_off[std::size_t(t)], e = f.tile_off[std::size_t(t) + 1];
    std::int32_t k = e;  // one past the last active entry: scanned from the back
    while (k > b && active[std::size_t(f.tile_list[std::size_t(k - 1)])] == 0) --k;
    end[std::size_t(t)] = k == b ? b : (after_last ? k : e);
  }
  return end;
}

#define MVHR_INSTANTIATE(T)                                              \
  template void bin_gaussians(ad::Tape<T>&, Frame<T>&, RasterizeStats*); \
  template std::span<std::int32_t> active_tile_ends(ad::Tape<T>&, const Frame<T>&, std::span<const std::uint8_t>, bool);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::splat::detail
