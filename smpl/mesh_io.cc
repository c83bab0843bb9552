#include "smpl/mesh_io.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>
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

ObjMesh read_obj(const std::string& path) {
  const std::string text = read_file(path);
  ObjMesh m;
  std::istringstream in(text);
  std::string line;
  std::size_t number = 0;
  const auto fail = [&](const std::string& what) {
    throw std::runtime_error(path + ":" + std::to_string(number) + ": " + what);
  };
  const auto space = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; };
  std::vector<long long> face_refs;
  while (std::getline(in, line)) {
    ++number;
    if (const std::size_t hash = line.find('#'); hash != std::string::npos) line.resize(hash);  // a comment
    std::size_t at = 0;
    while (at < line.size() && space(line[at])) ++at;
    // The statement's keyword: "v" and "f" are read, every other one ("vn", "vt", "g", "s", "o", ...) skipped.
    std::size_t end = at;
    while (end < line.size() && !space(line[end])) ++end;
    const std::string keyword = line.substr(at, end - at);
    if (keyword != "v" && keyword != "f") continue;
    const char* p = line.c_str() + end;
    if (keyword == "v") {
      for (int k = 0; k < 3; ++k) {
        char* stop = nullptr;
        const double x = std::strtod(p, &stop);
        if (stop == p || (*stop != '\0' && !space(*stop))) fail("a vertex needs three numbers (\"v x y z\")");
        if (!std::isfinite(x)) fail("a vertex coordinate is not finite");
        m.vertices.push_back(x);
        p = stop;
      }
    } else {
      int corners = 0;
      while (true) {
        while (*p != '\0' && space(*p)) ++p;
        if (*p == '\0') break;
        char* stop = nullptr;
        const long long idx = std::strtoll(p, &stop, 10);
        if (stop == p || (*stop != '\0' && *stop != '/' && !space(*stop)))
          fail("a face corner is not a vertex index (\"f a b c\", each a or a/t or a/t/n or a//n)");
        if (idx <= 0) fail("face index " + std::to_string(idx) + ": only positive (absolute) indices are read");
        face_refs.push_back(idx - 1);
        ++corners;
        p = stop;
        while (*p != '\0' && !space(*p)) ++p;  // "/t/n" parts
      }
      if (corners != 3) fail("a face has " + std::to_string(corners) + " corners; only triangles are read");
    }
  }
  if (m.vertices.empty()) throw std::runtime_error(path + ": no vertex (\"v x y z\" lines)");
  for (const long long r : face_refs) {
    if (r >= (long long)m.vertex_count())
      throw std::runtime_error(path + ": a face uses vertex " + std::to_string(r + 1) + " of " +
                               std::to_string(m.vertex_count()));
    m.faces.push_back(std::int32_t(r));
  }
  return m;
}

}  // namespace mvhr::smpl
