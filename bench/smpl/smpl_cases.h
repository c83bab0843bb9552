// The SMPL benchmark cases, shared by `mvhr bench smpl` and bench/smpl/smpl_benchmark.cc.
#pragma once

#include <functional>
#include <string>
#include <vector>

namespace mvhr::bench {

// lbs_p{1,4,16}_forward and lbs_p{1,4,16}_train: the full body model (6D pose, 10 betas, translation, scale) in
// float32 on random SMPL-shaped arrays (6890 vertices, 207 pose blend shapes), forward only or forward + backward
// of loss = mean(vertices²) + mean(joints²) to every input.
std::vector<std::string> smpl_case_names();

// Builds the case's model and inputs (seeded) and returns one step as a closure owning that state.
// Throws std::invalid_argument for an unknown name.
std::function<void()> make_smpl_case(const std::string& name);

}  // namespace mvhr::bench
