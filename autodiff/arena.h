// Arena: a bump allocator whose memory is kept across resets, so a replayed graph allocates nothing.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace mvhr::ad {

class Arena {
 public:
  static constexpr std::size_t kAlign = 64;
  Arena() = default;
  Arena(const Arena&) = delete;
  Arena& operator=(const Arena&) = delete;
  ~Arena();

  // Uninitialised, 64-byte aligned memory valid until the next reset().
  void* allocate(std::size_t bytes);
  // Forgets every allocation. When the last cycle needed more than one block, they are replaced by one block of
  // the cycle's total use (+1/16), so the next identical cycle fits without a system allocation.
  void reset();

  std::size_t bytes_in_use() const { return in_use_; }
  std::size_t capacity() const;
  std::int64_t system_allocations() const { return system_allocations_; }

 private:
  struct Block {
    std::byte* data;
    std::size_t size;
    std::size_t used;
  };
  void add_block(std::size_t min_bytes);
  std::vector<Block> blocks_;
  std::size_t current_ = 0;
  std::size_t in_use_ = 0;
  std::int64_t system_allocations_ = 0;
};

}  // namespace mvhr::ad
