// Interposes the malloc family to count allocations; forwards to glibc's implementation. Linked into the
// benchmark programs and `mvhr` so `mvhr bench` can report allocations per training step.
#include "bench/alloc_counter.h"

#include <atomic>
#include <cstddef>

#ifdef MVHR_NO_ALLOC_COUNTER
namespace mvhr::bench {
std::int64_t allocation_count() { return 0; }
}  // namespace mvhr::bench
#else

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
}

namespace {
std::atomic<std::int64_t> g_allocations{0};
inline void count() { g_allocations.fetch_add(1, std::memory_order_relaxed); }
}  // namespace

namespace mvhr::bench {
std::int64_t allocation_count() { return g_allocations.load(std::memory_order_relaxed); }
}  // namespace mvhr::bench

extern "C" {
void* malloc(std::size_t n) {
  count();
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t s) {
  count();
  return __libc_calloc(n, s);
}
void* realloc(void* p, std::size_t n) {
  count();
  return __libc_realloc(p, n);
}
void* memalign(std::size_t a, std::size_t n) {
  count();
  return __libc_memalign(a, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) {
  count();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) {
  count();
  void* p = __libc_memalign(a, n);
  if (!p) return 12;  // ENOMEM
  *out = p;
  return 0;
}
}
#endif  // MVHR_NO_ALLOC_COUNTER
