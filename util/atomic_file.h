// Atomic file output: write to a temporary file beside the target, fsync, then rename over the target.
#pragma once

#include <functional>
#include <ostream>
#include <string>
#include <string_view>

namespace mvhr {

// Calls write(stream) on a temporary file in the target's folder and renames it to `path` when write returns
// and the stream is good. On any failure (exception from write, I/O error) the temporary file is removed, the
// target is left as it was, and std::runtime_error names the file. Creates missing parent folders.
void write_file_atomic(const std::string& path, const std::function<void(std::ostream&)>& write);

// Convenience: atomically writes `contents` to `path`.
void write_file_atomic(const std::string& path, std::string_view contents);

// Reads a whole file; throws std::runtime_error naming the file when it cannot be opened or read.
std::string read_file(const std::string& path);

}  // namespace mvhr
