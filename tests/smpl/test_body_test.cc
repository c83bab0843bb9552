// The generated test body: a closed, outward-oriented mesh in the official layout whose regressed joints are the
// hand-placed ones, with normalised weights; written and read back through the real loader.
#include "smpl/test_body.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <map>

#include "geom/kinematics.h"
#include "smpl/mesh_io.h"
#include "util/atomic_file.h"

namespace mvhr::smpl {
namespace {

TEST(TestBody, IsAClosedOutwardMeshWithSmplLayout) {
  const SmplModelData m = make_test_body();
  EXPECT_EQ(m.num_vertices(), 3416);
  EXPECT_EQ(m.num_faces(), 6720);
  EXPECT_EQ(m.num_betas(), 10);
  for (int j = 0; j < 24; ++j) EXPECT_EQ(m.parents[std::size_t(j)], geom::kSmplParents[j]);
  // Closed and consistently oriented: every directed edge appears once and its reverse once.
  std::map<std::pair<int, int>, int> edges;
  for (int f = 0; f < m.num_faces(); ++f)
    for (int e = 0; e < 3; ++e) ++edges[{m.faces[std::size_t(f * 3 + e)], m.faces[std::size_t(f * 3 + (e + 1) % 3)]}];
  for (const auto& [e, n] : edges) {
    ASSERT_EQ(n, 1);
    ASSERT_EQ(edges.count({e.second, e.first}), 1u);
  }
  // Outward: the signed volume Σ (a·(b×c))/6 of each 240-face component is positive.
  for (int c = 0; c < m.num_faces() / 240; ++c) {
    double vol = 0;
    for (int f = c * 240; f < (c + 1) * 240; ++f) {
      Eigen::Vector3d p[3];
      for (int k = 0; k < 3; ++k) {
        const int v = m.faces[std::size_t(f * 3 + k)];
        p[k] = Eigen::Vector3d(m.v_template[v * 3], m.v_template[v * 3 + 1], m.v_template[v * 3 + 2]);
      }
      vol += p[0].dot(p[1].cross(p[2])) / 6;
    }
    EXPECT_GT(vol, 0) << "component " << c;
  }
  for (int v = 0; v < m.num_vertices(); ++v) {
    double s = 0;
    for (int j = 0; j < 24; ++j) s += m.weights[v * 24 + j];
    ASSERT_NEAR(s, 1.0, 1e-12);
  }
  // The pelvis is near the origin, the head above, the feet about a metre below (y up).
  double J[24][3] = {};
  for (int j = 0; j < 24; ++j)
    for (int v = 0; v < m.num_vertices(); ++v)
      for (int k = 0; k < 3; ++k) J[j][k] += m.j_regressor[j * m.num_vertices() + v] * m.v_template[v * 3 + k];
  EXPECT_NEAR(J[0][1], -0.223, 1e-9);
  EXPECT_NEAR(J[15][1], 0.353, 1e-9);
  EXPECT_NEAR(J[7][1], -1.087, 1e-9);
  EXPECT_NEAR(J[20][0], 0.682, 1e-9);  // left wrist at +x
}

TEST(TestBody, LoadsThroughTheOfficialLoader) {
  const SmplModelData m = make_test_body();
  const std::string p = (std::filesystem::temp_directory_path() / "mvhr_test_body.npz").string();
  write_smpl_model(p, m, true);
  const SmplModelData r = load_smpl_model(p);
  EXPECT_EQ(r.num_vertices(), m.num_vertices());
  EXPECT_EQ(r.faces, m.faces);
  EXPECT_EQ(r.posedirs.span()[100], m.posedirs.span()[100]);
}

TEST(MeshIo, ObjAndPlyHoldEveryVertexAndFace) {
  const SmplModelData m = make_test_body();
  const auto dir = std::filesystem::temp_directory_path();
  const std::string obj = (dir / "mvhr_body.obj").string(), ply = (dir / "mvhr_body.ply").string();
  write_obj(obj, m.v_template.span(), m.faces);
  write_ply(ply, m.v_template.span(), m.faces);
  const std::string o = read_file(obj), p = read_file(ply);
  int nv = 0, nf = 0;
  for (std::size_t i = 0; i < o.size(); ++i)
    if (i == 0 || o[i - 1] == '\n') nv += o.compare(i, 2, "v ") == 0, nf += o.compare(i, 2, "f ") == 0;
  EXPECT_EQ(nv, m.num_vertices());
  EXPECT_EQ(nf, m.num_faces());
  EXPECT_NE(o.find("\nf 1 2 14\n"), std::string::npos);  // 1-based indices
  const std::size_t header = p.find("end_header\n") + 11;
  EXPECT_EQ(p.size(), header + std::size_t(m.num_vertices()) * 12 + std::size_t(m.num_faces()) * 13);
  EXPECT_THROW(write_obj(obj, m.v_template.span(), std::vector<std::int32_t>{0, 1, 99999}), std::invalid_argument);
}

TEST(MeshIo, ObjReadsBackWhatWasWritten) {
  const SmplModelData m = make_test_body();
  const auto dir = std::filesystem::temp_directory_path();
  const std::string obj = (dir / "mvhr_body_back.obj").string();
  write_obj(obj, m.v_template.span(), m.faces);
  const ObjMesh r = read_obj(obj);
  ASSERT_EQ(r.vertex_count(), std::size_t(m.num_vertices()));
  EXPECT_EQ(r.faces, m.faces);
  for (std::size_t i = 0; i < r.vertices.size(); ++i)
    ASSERT_NEAR(r.vertices[i], m.v_template.span()[i], 5e-7) << i;  // written with 6 decimals
}

TEST(MeshIo, ObjReaderNamesTheLineOfAFault) {
  const auto dir = std::filesystem::temp_directory_path();
  const auto fails = [&](const std::string& text, const std::string& what) {
    const std::string p = (dir / "mvhr_bad.obj").string();
    write_file_atomic(p, std::string_view(text));
    try {
      read_obj(p);
      ADD_FAILURE() << "accepted: " << text;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << e.what();
    }
  };
  fails("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "uses vertex 4 of 3");
  fails("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3 4\n", ":5: a face has 4 corners");
  fails("v 0 0\n", ":1: a vertex needs three numbers");
  fails("v 0 nan 0\n", ":1: a vertex coordinate is not finite");
  fails("v 0 0 0\nf -1 -2 -3\n", ":2: face index -1");
  fails("# nothing\n", "no vertex");
  fails("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3abc\n", ":4: a face corner is not a vertex index");
  fails("v 0 0 0x\n", ":1: a vertex needs three numbers");
  fails("v 0 0 0\n\tf 1 2 3 4\n", ":2: a face has 4 corners");  // indented and tab-separated lines are read
  // Texture and normal indices are read past; comments, tabs, indentation and CRLF are accepted.
  const std::string p = (dir / "mvhr_ok.obj").string();
  write_file_atomic(p, std::string_view("v 0 0 0\r\n  v\t1 0 0 # x\nv 0 1 0\nvn 0 0 1\nf 1/1/1 2/2/1 3//1  # tri\r\n"));
  const ObjMesh ok = read_obj(p);
  EXPECT_EQ(ok.faces, (std::vector<std::int32_t>{0, 1, 2}));
  EXPECT_EQ(ok.vertices, (std::vector<double>{0, 0, 0, 1, 0, 0, 0, 1, 0}));
}

}  // namespace
}  // namespace mvhr::smpl
