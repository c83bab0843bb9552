// The mvhr subcommands: one function per command (apps/cmd_<name>.cc) and the explicit table main() dispatches on.
#pragma once

#include <span>
#include <string>
#include <string_view>

namespace mvhr::cli {

// Keep in sync with project(mvhr VERSION ...) in CMakeLists.txt (tests/apps check it).
inline constexpr std::string_view kVersion = "0.1.0";

// A subcommand gets the arguments after its name. It prints its own --help (print_help in apps/args.h) and returns
// the exit status; bad usage or input is reported by throwing (UsageError, ConfigError, std::invalid_argument,
// std::runtime_error), which main() turns into "mvhr <cmd>: <message>" on stderr and exit status 2.
using CommandFn = int (*)(std::span<const std::string> args);

struct CommandInfo {
  std::string_view name;
  std::string_view summary;  // one line for "mvhr --help"
  CommandFn run;
};

int cmd_config(std::span<const std::string> args);
int cmd_fit(std::span<const std::string> args);
int cmd_bench(std::span<const std::string> args);
int cmd_ckpt(std::span<const std::string> args);
int cmd_render(std::span<const std::string> args);
int bench_splat(std::span<const std::string> args);     // `mvhr bench splat` (apps/bench_splat.cc)
int bench_pipeline(std::span<const std::string> args);  // `mvhr bench pipeline` (apps/bench_pipeline.cc)
int bench_register(std::span<const std::string> args);  // `mvhr bench register` (apps/bench_register.cc)
int bench_stream(std::span<const std::string> args);    // `mvhr bench stream` (apps/bench_stream.cc)
int cmd_smpl(std::span<const std::string> args);
int cmd_eval(std::span<const std::string> args);
int cmd_infer(std::span<const std::string> args);
int cmd_report(std::span<const std::string> args);
int cmd_check(std::span<const std::string> args);
int cmd_synth(std::span<const std::string> args);
int cmd_train(std::span<const std::string> args);
int cmd_sweep(std::span<const std::string> args);
int cmd_masks(std::span<const std::string> args);
int cmd_view(std::span<const std::string> args);

// Every subcommand, in the order "mvhr --help" lists them (defined in apps/commands.cc). An explicit table, not
// static self-registration: the commands live in a static library, whose unreferenced objects the linker drops.
std::span<const CommandInfo> commands();
const CommandInfo* find_command(std::string_view name);  // nullptr if unknown

}  // namespace mvhr::cli
