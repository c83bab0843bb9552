// Internal to splat/ (not public API): tile binning of the projected Gaussians.
//
// The visible Gaussians in (depth, index) order and, per 16 × 16 tile, the list of those whose pixel box touches it,
// front to back; and the tiles some active Gaussian touches.
#pragma once

#include <cstdint>
#include <span>

#include "splat/frame.h"

namespace mvhr::splat::detail {

// Bins the projected Gaussians f.proj into f.tiles_x × f.tiles_y tiles: fills f.vis, f.g_off, f.g_slots,
// f.tile_off and f.tile_list (in the tape's arena) and the visible/intersection counts of stats. The lists are
// those of one serial pass, on any number of threads. Throws std::invalid_argument past 2^31 intersections.
template <class T>
void bin_gaussians(ad::Tape<T>& tape, Frame<T>& f, RasterizeStats* stats);

// [tiles]: 1 for a tile whose list holds a Gaussian with active[i] != 0 (active [N]), else 0.
template <class T>
std::span<std::uint8_t> active_tiles(ad::Tape<T>& tape, const Frame<T>& f, std::span<const std::uint8_t> active);

}  // namespace mvhr::splat::detail
