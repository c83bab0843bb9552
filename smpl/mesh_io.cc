#include "smpl/mesh_io.h"

#include <cstdio>
#include <stdexcept>

#include "util/atomic_file.h"

namespace mvhr::smpl {

namespace {

void check_mesh(std::span<const double> vertices, std::span<const std::int32_t> faces) {
  if (vertices.size() % 3 != 0 || faces.size() % 3 != 0)
    throw std::invalid_argument("mesh export: vertices and faces must be [N, 3] arrays");
  const auto V = std::int64_t(vertices.size() / 3);
  for (std::size_t i = 0; i < faces.size(); ++i)
    if (faces[i] < 0 || faces[i] >= V)
      throw std::invalid_argument("mesh export: face index " + std::to_string(faces[i]) + " outside [0, " +
                                  std::to_string(V) + ")");
}

}  // namespace

void write_obj(const std::string& path, std::span<const double> vertices, std::span<const std::int32_t> faces) {
  check_mesh(vertices, faces);
  write_file_atomic(path, [&](std::ostream& out) {
    out << "# mvhr posed body: " << vertices.size() / 3 << " vertices, " << faces.size() / 3 << " faces\n";
    char line[128];
    for (std::size_t v = 0; v < vertices.size(); v += 3) {
      std::snprintf(line, sizeof line, "v %.6f %.6f %.6f\n", vertices[v], vertices[v + 1], vertices[v + 2]);
      out << line;
    }
    for (std::size_t f = 0; f < faces.size(); f += 3)
      out << "f " << faces[f] + 1 << ' ' << faces[f + 1] + 1 << ' ' << faces[f + 2] + 1 << '\n';
  });
}

void write_ply(const std::string& path, std::span<const double> vertices, std::span<const std::int32_t> faces) {
  check_mesh(vertices, faces);
  write_file_atomic(path, [&](std::ostream& out) {
    out << "ply\nformat binary_little_endian 1.0\ncomment mvhr posed body\nelement vertex " << vertices.size() / 3
        << "\nproperty float x\nproperty float y\nproperty float z\nelement face " << faces.size() / 3
        << "\nproperty list uchar int vertex_indices\nend_header\n";
    for (double x : vertices) {
      const float f = float(x);
      out.write(reinterpret_cast<const char*>(&f), sizeof f);
    }
    for (std::size_t f = 0; f < faces.size(); f += 3) {
      const unsigned char n = 3;
      out.write(reinterpret_cast<const char*>(&n), 1);
      out.write(reinterpret_cast<const char*>(&faces[f]), 3 * sizeof(std::int32_t));
    }
  });
}

}  // namespace mvhr::smpl
