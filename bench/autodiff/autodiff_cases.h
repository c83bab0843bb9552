// The autodiff benchmark cases, shared by `mvhr bench autodiff` and bench/autodiff/autodiff_benchmark.cc.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace mvhr::bench {

// mlp65536_forward, mlp65536_train, mlp200000_train, contrastive50000_train, fk64_train (and _forward variants
// of the last two).
std::vector<std::string> autodiff_case_names();

// Builds the case's data and model (seeded) and returns one step as a closure that owns that state.
// Throws std::invalid_argument for an unknown name.
std::function<void()> make_autodiff_case(const std::string& name);

}  // namespace mvhr::bench
