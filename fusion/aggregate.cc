#include "fusion/aggregate.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>
#include <unordered_map>

namespace mvhr::fusion {

namespace {

struct CellKey {
  std::int64_t x, y, z;
  bool operator==(const CellKey&) const = default;
  bool operator<(const CellKey& o) const { return std::tie(x, y, z) < std::tie(o.x, o.y, o.z); }
};
struct CellHash {
  std::size_t operator()(const CellKey& k) const {
    return std::size_t((k.x * 73856093) ^ (k.y * 19349663) ^ (k.z * 83492791));
  }
};

CellKey cell_of(const Eigen::Vector3f& x, double size) {
  return {std::int64_t(std::floor(x.x() / size)), std::int64_t(std::floor(x.y() / size)),
          std::int64_t(std::floor(x.z() / size))};
}

// Points bucketed in cubes of side `size`.
using Grid = std::unordered_map<CellKey, std::vector<std::int32_t>, CellHash>;
Grid make_grid(const Eigen::MatrixX3f& x, double size) {
  Grid g;
  for (Eigen::Index i = 0; i < x.rows(); ++i) g[cell_of(x.row(i).transpose(), size)].push_back(std::int32_t(i));
  return g;
}

// fn(j) for every point j of `g` in the 27 cells around `c`, cell by cell in one fixed order (dx, then dy, then dz,
// each from −1 to 1), so that sums over them come out the same every time.
template <class Fn>
void for_each_near(const Grid& g, const CellKey& c, Fn&& fn) {
  for (std::int64_t dx = -1; dx <= 1; ++dx)
    for (std::int64_t dy = -1; dy <= 1; ++dy)
      for (std::int64_t dz = -1; dz <= 1; ++dz) {
        const auto it = g.find({c.x + dx, c.y + dy, c.z + dz});
        if (it == g.end()) continue;
        for (std::int32_t j : it->second) fn(j);
      }
}

}  // namespace

TokenSet aggregate(const LiftedPoints& pts, const AggregateOptions& o, AggregateStats* stats) {
  if (!(o.sigma > 0)) throw std::invalid_argument("aggregate: sigma must be > 0");
  const Eigen::Index N = pts.size(), F = pts.f.cols();
  // Seeds: one per occupied σ-cell, in cell order.
  std::map<CellKey, std::vector<std::int32_t>> cells;
  for (Eigen::Index i = 0; i < N; ++i) cells[cell_of(pts.x.row(i).transpose(), o.sigma)].push_back(std::int32_t(i));
  const Grid coarse = make_grid(pts.x, 3 * o.sigma);
  const double r2 = 9 * o.sigma * o.sigma, inv2s2 = 1.0 / (2 * o.sigma * o.sigma);
  // Each seed on its own (in parallel; every seed's sums run in a fixed order), then the kept ones compacted in
  // cell order.
  std::vector<const std::vector<std::int32_t>*> seeds;
  seeds.reserve(cells.size());
  for (const auto& [key, members] : cells) seeds.push_back(&members);
  const Eigen::Index S = Eigen::Index(seeds.size());
  TokenSet t;
  t.p.resize(S, 3);
  t.f.resize(S, F);
  t.c.resize(S);
  t.weight.resize(S);
  std::vector<char> kept(seeds.size(), 0);
  const int shifts = o.merge_radius > 0 ? o.merge_shifts : 0;
#pragma omp parallel if (S > 256)
  {
    Eigen::VectorXd facc(F);
#pragma omp for schedule(dynamic, 64)
    for (Eigen::Index i = 0; i < S; ++i) {
      const std::vector<std::int32_t>& members = *seeds[std::size_t(i)];
      Eigen::Vector3d s = Eigen::Vector3d::Zero();
      double csum = 0;
      for (std::int32_t j : members) {
        s += double(pts.c[j]) * pts.x.row(j).transpose().cast<double>();
        csum += pts.c[j];
      }
      if (!(csum > 0)) continue;
      s /= csum;
      const double ci = csum / double(members.size());
      Eigen::Vector3d pacc;
      double wsum = 0;
      // The kernel sums about s; with merging on, s first moves to the local mean `shifts` times (mean shift), so
      // that the seeds of one noisy surface gather on it before they are merged.
      for (int pass = 0; pass <= shifts; ++pass) {
        const bool last = pass == shifts;
        if (pass > 0) {
          if (!(wsum > 0)) break;
          s = pacc / wsum;
        }
        const CellKey cc = cell_of(s.cast<float>(), 3 * o.sigma);
        pacc.setZero();
        if (last) facc.setZero();
        wsum = 0;
        for_each_near(coarse, cc, [&](std::int32_t j) {
          const Eigen::Vector3d xj = pts.x.row(j).transpose().cast<double>();
          const double d2 = (xj - s).squaredNorm();
          if (d2 > r2) return;
          const double w = ci * double(pts.c[j]) * std::exp(-d2 * inv2s2);
          wsum += w;
          pacc += w * xj;
          if (last) facc += w * pts.f.row(j).transpose().cast<double>();
        });
      }
      if (!(wsum >= o.min_weight) || !(wsum > 0)) continue;
      t.p.row(i) = (pacc / wsum).cast<float>().transpose();
      t.f.row(i) = (facc / wsum).cast<float>().transpose();
      t.c[i] = float(ci);
      t.weight[i] = float(wsum);
      kept[std::size_t(i)] = 1;
    }
  }
  Eigen::Index k = 0;
  for (Eigen::Index i = 0; i < S; ++i) {
    if (!kept[std::size_t(i)]) continue;
    if (k != i) {
      t.p.row(k) = t.p.row(i);
      t.f.row(k) = t.f.row(i);
      t.c[k] = t.c[i];
      t.weight[k] = t.weight[i];
    }
    ++k;
  }
  const std::int64_t dropped = std::int64_t(S - k);
  t.p.conservativeResize(k, 3);
  t.f.conservativeResize(k, F);
  t.c.conservativeResize(k);
  t.weight.conservativeResize(k);
  const std::int64_t before_merge = k;
  if (o.merge_radius > 0 && k > 1) t = merge_tokens(t, o.merge_radius * o.sigma);
  if (stats) {
    stats->points = N;
    stats->seeds = std::int64_t(cells.size());
    stats->tokens = t.size();
    stats->dropped = dropped;
    stats->merged = before_merge - std::int64_t(t.size());
  }
  return t;
}

TokenSet merge_tokens(const TokenSet& t, double radius) {
  if (!(radius > 0)) throw std::invalid_argument("merge_tokens: radius must be > 0");
  const Eigen::Index T = t.size(), F = t.f.cols();
  // Heaviest first (ties: the earlier token); each token joins the nearest kept token within `radius` (ties: the
  // heavier), else it is kept. Kept tokens are looked up at their own positions, not at their merged means, so
  // the outcome depends on nothing but the weight order.
  std::vector<std::int32_t> order(static_cast<std::size_t>(T));
  for (Eigen::Index i = 0; i < T; ++i) order[std::size_t(i)] = std::int32_t(i);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::int32_t a, std::int32_t b) { return t.weight[a] > t.weight[b]; });
  std::vector<std::int32_t> owner(std::size_t(T), -1), rank(std::size_t(T), 0);
  Grid kept;
  const double r2 = radius * radius;
  for (std::size_t n = 0; n < order.size(); ++n) {
    const std::int32_t i = order[n];
    rank[std::size_t(i)] = std::int32_t(n);
    const CellKey c = cell_of(t.p.row(i).transpose(), radius);
    std::int32_t best = -1;
    double best_d2 = r2;
    for_each_near(kept, c, [&](std::int32_t j) {
      const double d2 = (t.p.row(j) - t.p.row(i)).cast<double>().squaredNorm();
      if (d2 < best_d2 || (d2 == best_d2 && best >= 0 && rank[std::size_t(j)] < rank[std::size_t(best)]))
        best = j, best_d2 = d2;
    });
    if (best >= 0) {
      owner[std::size_t(i)] = best;
    } else {
      owner[std::size_t(i)] = i;
      kept[c].push_back(i);
    }
  }
  // The kept tokens in their input order, each the weight-weighted mean of its members.
  std::vector<std::int32_t> slot(std::size_t(T), -1);
  Eigen::Index K = 0;
  for (Eigen::Index i = 0; i < T; ++i)
    if (owner[std::size_t(i)] == i) slot[std::size_t(i)] = std::int32_t(K++);
  Eigen::MatrixX3d p = Eigen::MatrixX3d::Zero(K, 3);
  Eigen::MatrixXd f = Eigen::MatrixXd::Zero(K, F);
  Eigen::VectorXd c = Eigen::VectorXd::Zero(K), w = Eigen::VectorXd::Zero(K);
  for (Eigen::Index i = 0; i < T; ++i) {
    const std::int32_t s = slot[std::size_t(owner[std::size_t(i)])];
    const double wi = t.weight[i];
    p.row(s) += wi * t.p.row(i).cast<double>();
    f.row(s) += wi * t.f.row(i).cast<double>();
    c[s] += wi * double(t.c[i]);
    w[s] += wi;
  }
  TokenSet out;
  out.p.resize(K, 3);
  out.f.resize(K, F);
  out.c.resize(K);
  out.weight.resize(K);
  for (Eigen::Index s = 0; s < K; ++s) {
    out.p.row(s) = (p.row(s) / w[s]).cast<float>();
    out.f.row(s) = (f.row(s) / w[s]).cast<float>();
    out.c[s] = float(c[s] / w[s]);
    out.weight[s] = float(w[s]);
  }
  return out;
}

std::vector<std::pair<std::int32_t, std::int32_t>> neighbour_pairs(const Eigen::MatrixX3f& p, double radius) {
  if (!(radius > 0)) throw std::invalid_argument("neighbour_pairs: radius must be > 0");
  const Grid g = make_grid(p, radius);
  const double r2 = radius * radius;
  std::vector<std::pair<std::int32_t, std::int32_t>> out;
  for (Eigen::Index i = 0; i < p.rows(); ++i) {
    const CellKey c = cell_of(p.row(i).transpose(), radius);
    for_each_near(g, c, [&](std::int32_t j) {
      if (j > i && (p.row(j) - p.row(i)).squaredNorm() < r2) out.emplace_back(std::int32_t(i), j);
    });
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace mvhr::fusion
