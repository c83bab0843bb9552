#include "fusion/reproject.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "geom/rotation.h"

namespace mvhr::fusion {

Samples sample_views(const Eigen::MatrixX3f& p, std::span<const std::int32_t> tokens, std::span<const SampleView> views,
                     double eps) {
  Eigen::Index C = -1;
  for (std::size_t v = 0; v < views.size(); ++v) {
    Eigen::Index c = 0;
    const std::size_t n = std::size_t(views[v].width) * std::size_t(views[v].height);
    if (views[v].depth.size() != n)
      throw std::invalid_argument("sample_views: view " + std::to_string(v) + ": depth must hold " + std::to_string(n));
    for (const RowMatrixXf* m : views[v].maps) {
      if (!m || m->rows() != Eigen::Index(n))
        throw std::invalid_argument("sample_views: view " + std::to_string(v) + ": every map must be [" +
                                    std::to_string(n) + ", C]");
      c += m->cols();
    }
    if (C >= 0 && c != C) throw std::invalid_argument("sample_views: views have different map channel counts");
    C = c;
  }
  for (std::int32_t t : tokens)
    if (t < 0 || t >= p.rows()) throw std::invalid_argument("sample_views: token index out of range");
  // Tokens in chunks, each chunk's samples on its own (in parallel), then joined in token order.
  struct Chunk {
    std::vector<std::int32_t> token, view;
    std::vector<Eigen::Vector2f> uv;
    std::vector<float> rows;
  };
  constexpr std::size_t kChunk = 256;
  const std::size_t nchunks = (tokens.size() + kChunk - 1) / kChunk;
  std::vector<Chunk> chunks(nchunks);
#pragma omp parallel for schedule(dynamic, 1) if (nchunks > 1)
  for (std::size_t ci = 0; ci < nchunks; ++ci) {
    Chunk& out = chunks[ci];
    const std::size_t end = std::min(tokens.size(), (ci + 1) * kChunk);
    for (std::size_t k = ci * kChunk; k < end; ++k) {
      const std::int32_t t = tokens[k];
      const Eigen::Vector3d x = p.row(t).transpose().cast<double>();
      for (std::size_t v = 0; v < views.size(); ++v) {
        const SampleView& V = views[v];
        const Eigen::Vector3d xc = V.camera.to_camera(x);
        if (!(xc.z() > geom::kNearPlane)) continue;
        const double u = V.camera.fx * xc.x() / xc.z() + V.camera.cx, w = V.camera.fy * xc.y() / xc.z() + V.camera.cy;
        if (u < 0 || w < 0 || u >= V.camera.width || w >= V.camera.height) continue;
        const double fu = u * V.width / V.camera.width, fw = w * V.height / V.camera.height;
        float D = 0;
        sample_bilinear(V.depth, V.width, V.height, 1, fu, fw, &D);
        if (!(std::abs(xc.z() - double(D)) < eps * xc.z())) continue;
        out.token.push_back(t);
        out.view.push_back(std::int32_t(v));
        out.uv.emplace_back(float(u), float(w));
        for (const RowMatrixXf* m : V.maps) {
          const std::size_t at = out.rows.size();
          out.rows.resize(at + std::size_t(m->cols()));
          sample_bilinear(std::span<const float>(m->data(), std::size_t(m->size())), V.width, V.height, int(m->cols()),
                          fu, fw, out.rows.data() + at);
        }
      }
    }
  }
  Samples s;
  std::size_t total = 0;
  for (const Chunk& c : chunks) total += c.token.size();
  s.token.reserve(total);
  s.view.reserve(total);
  s.uv.reserve(total);
  s.g = RowMatrixXf(Eigen::Index(total), std::max<Eigen::Index>(C, 0));
  float* g = s.g.data();
  for (const Chunk& c : chunks) {
    s.token.insert(s.token.end(), c.token.begin(), c.token.end());
    s.view.insert(s.view.end(), c.view.begin(), c.view.end());
    s.uv.insert(s.uv.end(), c.uv.begin(), c.uv.end());
    g = std::copy(c.rows.begin(), c.rows.end(), g);
  }
  return s;
}

RowMatrixXf mean_samples(const Samples& s, Eigen::Index tokens, double delta) {
  if (s.token.size() != std::size_t(s.g.rows()))
    throw std::invalid_argument("mean_samples: " + std::to_string(s.token.size()) + " token indices for " +
                                std::to_string(s.g.rows()) + " sample rows");
  RowMatrixXf out = RowMatrixXf::Zero(tokens, s.g.cols());
  std::vector<float> n(std::size_t(tokens), 0.f);
  for (std::size_t k = 0; k < s.token.size(); ++k) {
    const std::int32_t t = s.token[k];
    if (t < 0 || t >= tokens)
      throw std::invalid_argument("mean_samples: sample " + std::to_string(k) + " has token " + std::to_string(t) +
                                  ", outside 0.." + std::to_string(tokens - 1));
    out.row(t) += s.g.row(Eigen::Index(k));
    n[std::size_t(t)] += 1.f;
  }
  for (Eigen::Index t = 0; t < tokens; ++t) out.row(t) /= n[std::size_t(t)] + float(delta);
  return out;
}

RowMatrixXf mean_sampled_rotations(const Samples& s, std::span<const RotationView> views, Eigen::Index tokens) {
  for (std::size_t v = 0; v < views.size(); ++v) {
    const RowMatrixXf* m = views[v].map;
    if (!m || m->rows() != Eigen::Index(views[v].width) * views[v].height || m->cols() != 6)
      throw std::invalid_argument("mean_sampled_rotations: view " + std::to_string(v) + ": the map must be [" +
                                  std::to_string(views[v].width * views[v].height) + ", 6]");
  }
  RowMatrixXf out = RowMatrixXf::Zero(tokens, 9);
  std::vector<int> n(std::size_t(tokens), 0);
  for (std::size_t k = 0; k < s.size(); ++k) {
    const std::int32_t t = s.token[k], v = s.view[k];
    if (t < 0 || t >= tokens || v < 0 || std::size_t(v) >= views.size())
      throw std::invalid_argument("mean_sampled_rotations: sample " + std::to_string(k) + " has token " +
                                  std::to_string(t) + " and view " + std::to_string(v) + ", outside 0.." +
                                  std::to_string(tokens - 1) + " and 0.." + std::to_string(views.size()) + " - 1");
    const RotationView& V = views[std::size_t(v)];
    const double fu = double(s.uv[k].x()) * V.width / V.camera.width;
    const double fw = double(s.uv[k].y()) * V.height / V.camera.height;
    float x[6];
    sample_bilinear(std::span<const float>(V.map->data(), std::size_t(V.map->size())), V.width, V.height, 6, fu, fw, x);
    geom::Vector6d six;
    for (int a = 0; a < 6; ++a) six[a] = double(x[a]);
    if (six.head<3>().norm() < 0.5 || six.tail<3>().norm() < 0.5) continue;
    const Eigen::Matrix3d R = V.camera.R.transpose() * geom::rot6d_to_matrix(six);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) out(t, 3 * a + b) += float(R(a, b));
    ++n[std::size_t(t)];
  }
  for (Eigen::Index t = 0; t < tokens; ++t)
    if (n[std::size_t(t)] > 0) out.row(t) /= float(n[std::size_t(t)]);
  return out;
}

std::vector<CentreSample> sampled_centres(const Samples& s, std::span<const RotationView> views, Eigen::Index tokens) {
  for (std::size_t v = 0; v < views.size(); ++v) {
    const RowMatrixXf* m = views[v].map;
    if (!m || m->rows() != Eigen::Index(views[v].width) * views[v].height || m->cols() != 3)
      throw std::invalid_argument("sampled_centres: view " + std::to_string(v) + ": the map must be [" +
                                  std::to_string(views[v].width * views[v].height) + ", 3]");
  }
  std::vector<CentreSample> out;
  for (std::size_t k = 0; k < s.size(); ++k) {
    const std::int32_t t = s.token[k], v = s.view[k];
    if (t < 0 || t >= tokens || v < 0 || std::size_t(v) >= views.size())
      throw std::invalid_argument("sampled_centres: sample " + std::to_string(k) + " has token " + std::to_string(t) +
                                  " and view " + std::to_string(v) + ", outside 0.." + std::to_string(tokens - 1) +
                                  " and 0.." + std::to_string(views.size()) + " - 1");
    const RotationView& V = views[std::size_t(v)];
    const int j = int(std::floor(double(s.uv[k].x()) * V.width / V.camera.width));
    const int i = int(std::floor(double(s.uv[k].y()) * V.height / V.camera.height));
    if (i < 0 || j < 0 || i >= V.height || j >= V.width) continue;
    const auto row = V.map->row(Eigen::Index(i) * V.width + j);
    if (!(row[2] >= 0.5f)) continue;
    out.push_back({t, v, Eigen::Vector2d(double(row[0]) * V.camera.width, double(row[1]) * V.camera.height)});
  }
  return out;
}

}  // namespace mvhr::fusion
