#include "autodiff/arena.h"

#include <algorithm>
#include <new>
#include <stdexcept>
#include <string>

namespace mvhr::ad {

namespace {
constexpr std::size_t kMinBlock = std::size_t(1) << 20;
std::size_t round_up(std::size_t n) { return (n + Arena::kAlign - 1) / Arena::kAlign * Arena::kAlign; }
}  // namespace

Arena::~Arena() {
  for (auto& b : blocks_) ::operator delete(b.data, std::align_val_t(kAlign));
}

void Arena::add_block(std::size_t min_bytes) {
  std::size_t size = std::max({min_bytes, kMinBlock, blocks_.empty() ? 0 : 2 * blocks_.back().size});
  blocks_.reserve(blocks_.size() + 1);  // so push_back cannot throw after the block exists
  auto* p = static_cast<std::byte*>(::operator new(size, std::align_val_t(kAlign)));
  ++system_allocations_;
  blocks_.push_back({p, size, 0});
}

void* Arena::allocate(std::size_t bytes) {
  if (bytes > (std::size_t(1) << 46))
    throw std::length_error("Arena: allocation of " + std::to_string(bytes) + " bytes");
  bytes = round_up(std::max<std::size_t>(bytes, 1));
  while (current_ < blocks_.size() && blocks_[current_].size - blocks_[current_].used < bytes) ++current_;
  if (current_ == blocks_.size()) add_block(bytes);
  Block& b = blocks_[current_];
  void* p = b.data + b.used;
  b.used += bytes;
  in_use_ += bytes;
  return p;
}

void Arena::reset() {
  std::size_t used_blocks = 0;
  for (auto& b : blocks_) used_blocks += b.used > 0;
  if (used_blocks > 1) {
    // One block for everything the cycle used, plus 1/16 for graphs that vary a little from step to step.
    const std::size_t total = in_use_ + in_use_ / 16;
    for (auto& b : blocks_) ::operator delete(b.data, std::align_val_t(kAlign));
    blocks_.clear();
    current_ = 0;
    in_use_ = 0;
    add_block(total);  // may throw bad_alloc: the arena is then empty but consistent
  }
  for (auto& b : blocks_) b.used = 0;
  current_ = 0;
  in_use_ = 0;
}

std::size_t Arena::capacity() const {
  std::size_t c = 0;
  for (auto& b : blocks_) c += b.size;
  return c;
}

}  // namespace mvhr::ad
