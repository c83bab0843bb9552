// Posed-mesh export: Wavefront OBJ (text) and PLY (binary little endian), written atomically.
#pragma once

#include <cstdint>
#include <span>
#include <string>

namespace mvhr::smpl {

// vertices [V, 3] (row-major, V = vertices.size() / 3), faces [F, 3] 0-based. Throws std::invalid_argument for a
// face index outside [0, V) and std::runtime_error naming the file on I/O failure.
void write_obj(const std::string& path, std::span<const double> vertices, std::span<const std::int32_t> faces);
// PLY: "vertex" with float x y z, "face" with "list uchar int vertex_indices".
void write_ply(const std::string& path, std::span<const double> vertices, std::span<const std::int32_t> faces);

}  // namespace mvhr::smpl
