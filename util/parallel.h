#pragma once
// A parallel loop that carries exceptions out of the OpenMP region.

#include <cstddef>
#include <exception>

namespace mvhr {

// f(k) for k in [0, n) on the OpenMP threads (dynamic, one index at a time); each index runs once. After the loop
// the exception of the lowest failing index is rethrown (deterministic whatever the scheduling). Inside another
// parallel region the loop runs on the calling thread alone (OpenMP's default: no nesting).
template <class F>
void parallel_for(std::size_t n, const F& f) {
  std::exception_ptr error;
  std::size_t error_at = n;
#pragma omp parallel for schedule(dynamic, 1) if (n > 1)
  for (std::size_t k = 0; k < n; ++k) {
    try {
      f(k);
    } catch (...) {
#pragma omp critical(mvhr_parallel_for)
      if (k < error_at) error = std::current_exception(), error_at = k;
    }
  }
  if (error) std::rethrow_exception(error);
}

}  // namespace mvhr
