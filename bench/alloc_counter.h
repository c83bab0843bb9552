// Counts heap allocations (malloc family, which operator new and Eigen use) made by the whole process.
#pragma once

#include <cstdint>

namespace mvhr::bench {
// Total number of malloc/calloc/realloc/aligned allocations since process start (all threads).
std::int64_t allocation_count();
}  // namespace mvhr::bench
