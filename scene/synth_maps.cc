#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <vector>

#include "geom/rotation.h"
#include "geom/se3.h"
#include "scene/synth_internal.h"

namespace mvhr::scene::synth_internal {

namespace {

constexpr float kSkyConfidence = 0.01f;  // below every surface's confidence (≥ 0.02)

// A fixed random projection [out, in] with N(0, 1/in) entries, from the dataset's feature seed.
Eigen::MatrixXf projection(std::uint64_t seed, std::uint64_t which, int out, int in) {
  Rng rng(mix(seed, which));
  Eigen::MatrixXf m(out, in);
  for (int r = 0; r < out; ++r)
    for (int c = 0; c < in; ++c) m(r, c) = float(rng.normal() / std::sqrt(double(in)));
  return m;
}

std::string channel_name(const char* group, int k) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%s.%03d", group, k);
  return buf;
}

}  // namespace

void simulate_maps(const SynthOptions& o, int index, const SceneLayout& scene, const std::vector<ViewRender>& renders,
                   const geom::Sim3& frame, Rng& rng, SceneBundle& b) {
  const int W = o.width, H = o.height;
  const int V = int(scene.gt_cams.size());
  const std::vector<Person>& persons = scene.persons;
  const std::vector<geom::Camera>& gt_cams = scene.gt_cams;
  const double scene_size = scene.scene_size;
  const BackboneNoiseOptions noise = o.noise.resolved();
  const int fw = W / o.stride, fh = H / o.stride;
  auto sample_pixel = [&](int fi, int fj) { return feature_sample_pixel(W, H, fw, fh, fi, fj); };
  const double s = frame.s;
  const geom::Sim3 to_est = frame.inverse();
  // Feature maps.
  constexpr int kGeoIn = 14, kPoseIn = kNumParts + smpl::kNumJoints, kAppIn = 11;
  constexpr int kBodyPoseIn = 6 * (smpl::kNumJoints - 1);  // romp: the body pose, 6D minus the identity's
  const bool romp = o.pose_maps == "romp";
  const Eigen::MatrixXf Pgeo = projection(o.feature_seed, 1, o.geo_channels, kGeoIn);
  const Eigen::MatrixXf Ppose = projection(o.feature_seed, 2, std::max(1, o.pose_channels), kPoseIn);
  // romp: the body-pose code is added through a projection of its own, so the maps are those of pose_maps
  // heatmaps plus P_body · x on person pixels.
  const Eigen::MatrixXf Pbody =
      romp ? projection(o.feature_seed, 4, std::max(1, o.pose_channels), kBodyPoseIn) : Eigen::MatrixXf();
  // romp: each person's body pose as view v's regressor sees it, [V][person] → kBodyPoseIn values (drawn from a
  // stream of its own, so the other noise of the scene is that of pose_maps heatmaps).
  std::vector<std::vector<Eigen::VectorXf>> body_pose_seen(static_cast<std::size_t>(V));
  if (romp && o.pose_channels > 0) {
    Rng prng(mix(mix(o.seed, std::uint64_t(index)), 0x9e3779b9ull));
    for (int v = 0; v < V; ++v)
      for (const Person& person : persons) {
        Eigen::VectorXf x(kBodyPoseIn);
        for (int j = 1; j < smpl::kNumJoints; ++j) {
          Vector3d aa;
          for (int a = 0; a < 3; ++a) aa[a] = person.smpl.body_pose[std::size_t(3 * (j - 1) + a)];
          const Matrix3d R = geom::axis_angle_to_matrix(aa) * geom::so3_exp(prng.normal3() * noise.pose_rad);
          for (int c = 0; c < 2; ++c)
            for (int a = 0; a < 3; ++a) x[6 * (j - 1) + 3 * c + a] = float(R(a, c) - (a == c ? 1.0 : 0.0));
        }
        body_pose_seen[std::size_t(v)].push_back(std::move(x));
      }
  }
  // orient_maps: each person's root orientation as view v's regressor sees it, in that camera's frame, [V][person]
  // → 6D (from a stream of its own as well).
  std::vector<std::vector<Eigen::Matrix<float, 6, 1>>> root_seen(static_cast<std::size_t>(V));
  if (o.orient_maps) {
    Rng orng(mix(mix(o.seed, std::uint64_t(index)), 0x85ebca6bull));
    for (int v = 0; v < V; ++v)
      for (const Person& person : persons) {
        Vector3d aa;
        for (int a = 0; a < 3; ++a) aa[a] = person.smpl.global_orient[std::size_t(a)];
        const Matrix3d R =
            gt_cams[std::size_t(v)].R * geom::axis_angle_to_matrix(aa) * geom::so3_exp(orng.normal3() * noise.pose_rad);
        root_seen[std::size_t(v)].push_back(geom::matrix_to_rot6d(R).cast<float>());
      }
  }
  // centre_maps: each person's pelvis projected into view v with the regressor's error, (u / W, v / H), [V][person];
  // NaN where it lies behind the camera (no value written).
  std::vector<std::vector<Eigen::Vector2f>> centre_seen(static_cast<std::size_t>(V));
  if (o.centre_maps) {
    Rng crng(mix(mix(o.seed, std::uint64_t(index)), 0xc2b2ae35ull));
    for (int v = 0; v < V; ++v)
      for (const Person& person : persons) {
        const Vector3d e = crng.normal3() * noise.centre_px;  // the third component is not used
        const auto uv = gt_cams[std::size_t(v)].project(person.joints.row(0).transpose());
        centre_seen[std::size_t(v)].push_back(
            uv ? Eigen::Vector2f(float((uv->x() + e.x()) / W), float((uv->y() + e.y()) / H))
               : Eigen::Vector2f::Constant(std::numeric_limits<float>::quiet_NaN()));
      }
  }
  const Eigen::MatrixXf Papp = projection(o.feature_seed, 3, std::max(1, o.app_channels), kAppIn);
  const float ss = float(o.semantic_strength);
  for (int v = 0; v < V; ++v) {
    const ViewRender& r = renders[std::size_t(v)];
    const geom::Camera& cam = gt_cams[std::size_t(v)];
    const std::size_t nf = std::size_t(fw) * std::size_t(fh);
    FloatImage& bb = b.views[std::size_t(v)].backbone;
    bb.width = fw, bb.height = fh;
    std::vector<float> Z(nf), conf(nf);
    std::vector<std::vector<float>> geo(std::size_t(o.geo_channels), std::vector<float>(nf));
    std::vector<std::vector<float>> pose(std::size_t(o.pose_channels), std::vector<float>(nf));
    std::vector<std::vector<float>> app(std::size_t(o.app_channels), std::vector<float>(nf));
    std::vector<std::vector<float>> orient(o.orient_maps ? 6u : 0u, std::vector<float>(nf, 0.f));
    std::vector<std::vector<float>> centre(o.centre_maps ? 3u : 0u, std::vector<float>(nf, 0.f));
    // Projected joints of everyone (heatmaps), in image coordinates.
    std::vector<std::vector<Eigen::Vector2d>> joints2d(persons.size());
    for (std::size_t k = 0; k < persons.size(); ++k)
      for (int jn = 0; jn < smpl::kNumJoints; ++jn) {
        const auto uv = cam.project(persons[k].joints.row(jn).transpose());
        joints2d[k].push_back(uv ? *uv : Eigen::Vector2d(-1e6, -1e6));
      }
    const double sigma_hm = double(o.stride);
    double far = 0;
    for (float d : r.depth)
      if (std::isfinite(d)) far = std::max(far, double(d));
    far = far > 0 ? 1.5 * far : 3 * scene_size;
    std::vector<float> ztrue(nf);
    for (int fi = 0; fi < fh; ++fi)
      for (int fj = 0; fj < fw; ++fj) {
        const std::size_t p = sample_pixel(fi, fj);
        ztrue[std::size_t(fi * fw + fj)] = r.cls[p] == kSky ? float(far) : r.depth[p];
      }
    for (int fi = 0; fi < fh; ++fi)
      for (int fj = 0; fj < fw; ++fj) {
        const std::size_t q = std::size_t(fi * fw + fj);
        const std::size_t p = sample_pixel(fi, fj);
        const bool sky = r.cls[p] == kSky;
        const double z = ztrue[q];
        Z[q] = float(z / s * (1 + noise.depth_mul * rng.normal()) + noise.depth_add * scene_size / s * rng.normal());
        Z[q] = std::max(Z[q], float(2 * geom::kNearPlane));
        // Confidence: lower at depth edges (relative jump to a 4-neighbour) and on the sky.
        double edge = 0;
        const int di[4] = {-1, 1, 0, 0}, dj[4] = {0, 0, -1, 1};
        for (int n = 0; n < 4; ++n) {
          const int ni = fi + di[n], nj = fj + dj[n];
          if (ni < 0 || nj < 0 || ni >= fh || nj >= fw) continue;
          edge = std::max(edge, std::abs(double(ztrue[std::size_t(ni * fw + nj)]) - z) / z);
        }
        conf[q] =
            sky ? kSkyConfidence : float(std::clamp(0.95 * std::exp(-edge / 0.1) + 0.03 * rng.normal(), 0.02, 1.0));
        // Geometry descriptor: position, normal and depth in the estimated frame, colour, weak class code, bias.
        Eigen::Matrix<float, kGeoIn, 1> g = Eigen::Matrix<float, kGeoIn, 1>::Zero();
        const Vector3d xw =
            sky ? cam.unproject((fj + 0.5) * W / fw, (fi + 0.5) * H / fh, z) : r.position[p].cast<double>();
        const Vector3d xe = to_est.apply(xw);
        const Vector3d ne = to_est.R * r.normal[p].cast<double>();
        g << float(xe.x()), float(xe.y()), float(xe.z()), float(ne.x()), float(ne.y()), float(ne.z()), Z[q],
            r.colour[p].x(), r.colour[p].y(), r.colour[p].z(), r.cls[p] == kPersonClass ? ss : 0.f,
            r.cls[p] == kGroundClass ? ss : 0.f, r.cls[p] == kOccluderClass ? ss : 0.f, 1.f;
        const Eigen::VectorXf gf = Pgeo * g;
        for (int c = 0; c < o.geo_channels; ++c)
          geo[std::size_t(c)][q] = gf[c] + float(noise.feature_noise * rng.normal());
        if (o.pose_channels > 0) {
          Eigen::Matrix<float, kPoseIn, 1> pd = Eigen::Matrix<float, kPoseIn, 1>::Zero();
          if (r.cls[p] == kPersonClass) pd[r.part[p]] = 1.f;
          const Eigen::Vector2d uv((fj + 0.5) * W / fw, (fi + 0.5) * H / fh);
          for (std::size_t k = 0; k < persons.size(); ++k)
            for (int jn = 0; jn < smpl::kNumJoints; ++jn) {
              const double d2 = (joints2d[k][std::size_t(jn)] - uv).squaredNorm();
              pd[kNumParts + jn] = std::max(pd[kNumParts + jn], float(std::exp(-d2 / (2 * sigma_hm * sigma_hm))));
            }
          Eigen::VectorXf pf = Ppose * pd;
          if (romp && r.cls[p] == kPersonClass) pf += Pbody * body_pose_seen[std::size_t(v)][std::size_t(r.object[p])];
          for (int c = 0; c < o.pose_channels; ++c)
            pose[std::size_t(c)][q] = pf[c] + float(noise.feature_noise * rng.normal());
        }
        if (o.orient_maps && r.cls[p] == kPersonClass)
          for (int c = 0; c < 6; ++c)
            orient[std::size_t(c)][q] = root_seen[std::size_t(v)][std::size_t(r.object[p])][c];
        if (o.centre_maps && r.cls[p] == kPersonClass) {
          const Eigen::Vector2f& cu = centre_seen[std::size_t(v)][std::size_t(r.object[p])];
          if (std::isfinite(cu.x())) centre[0][q] = cu.x(), centre[1][q] = cu.y(), centre[2][q] = 1.f;
        }
        if (o.app_channels > 0) {
          Eigen::Matrix<float, kAppIn, 1> ad_ = Eigen::Matrix<float, kAppIn, 1>::Zero();
          if (r.cls[p] == kPersonClass) ad_.head<8>() = persons[std::size_t(r.object[p])].code;
          ad_.tail<3>() = r.colour[p];
          const Eigen::VectorXf af = Papp * ad_;
          for (int c = 0; c < o.app_channels; ++c)
            app[std::size_t(c)][q] = af[c] + float(noise.feature_noise * rng.normal());
        }
      }
    bb.channels["Z"] = std::move(Z);
    bb.channels["conf"] = std::move(conf);
    for (int c = 0; c < o.geo_channels; ++c) bb.channels[channel_name("geo", c)] = std::move(geo[std::size_t(c)]);
    for (int c = 0; c < o.pose_channels; ++c) bb.channels[channel_name("pose", c)] = std::move(pose[std::size_t(c)]);
    for (int c = 0; c < o.app_channels; ++c) bb.channels[channel_name("app", c)] = std::move(app[std::size_t(c)]);
    for (std::size_t c = 0; c < orient.size(); ++c) bb.channels[channel_name("orient", int(c))] = std::move(orient[c]);
    for (std::size_t c = 0; c < centre.size(); ++c) bb.channels[channel_name("centre", int(c))] = std::move(centre[c]);
  }
}

}  // namespace mvhr::scene::synth_internal
