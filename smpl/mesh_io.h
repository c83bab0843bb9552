// Posed-mesh export: Wavefront OBJ (text) and PLY (binary little endian), written atomically.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace mvhr::smpl {

// vertices [V, 3] (row-major, V = vertices.size() / 3), faces [F, 3] 0-based. Throws std::invalid_argument for a
// face index outside [0, V) and std::runtime_error naming the file on I/O failure.
void write_obj(const std::string& path, std::span<const double> vertices, std::span<const std::int32_t> faces);
// PLY: "vertex" with float x y z, "face" with "list uchar int vertex_indices".
void write_ply(const std::string& path, std::span<const double> vertices, std::span<const std::int32_t> faces);

// A triangle mesh read back from OBJ: vertices [V, 3] row-major, faces [F, 3] 0-based.
struct ObjMesh {
  std::vector<double> vertices;
  std::vector<std::int32_t> faces;
  std::size_t vertex_count() const { return vertices.size() / 3; }
};
// Reads the "v x y z" and "f a b c" lines of an OBJ (a face's "a/t/n" forms take the vertex index; other line
// types, '#' comments and any indentation or blank are skipped). Throws std::runtime_error naming the file and line for
// a malformed or non-finite vertex, a face that is not a triangle or indexes no vertex (negative, relative indices are
// refused), or no vertex at all.
ObjMesh read_obj(const std::string& path);

}  // namespace mvhr::smpl
