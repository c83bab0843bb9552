// Process memory figures from /proc (Linux): the peak resident set size, and resetting it between measurements.
#pragma once

namespace mvhr {

// VmHWM of /proc/self/status in MiB (0 where /proc is unavailable).
double peak_rss_mb();
// Resets the peak to the current RSS (writes 5 to /proc/self/clear_refs; a no-op where that is not allowed).
void reset_peak_rss();

}  // namespace mvhr
