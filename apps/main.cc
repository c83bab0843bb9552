// mvhr: the command line. Dispatches "mvhr <command> [args...]" through the table in apps/commands.cc.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <iostream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "apps/args.h"
#include "apps/commands.h"
#include "train/config.h"
#include "util/log.h"
#include "util/mpi.h"
#include "util/threads.h"

namespace {

using namespace mvhr::cli;

void print_overview(std::ostream& out) {
  out << "usage: mvhr <command> [options]\n\nmvhr " << kVersion
      << ": multi-view 3D human reconstruction (training, inference, evaluation).\n\ncommands:\n";
  std::size_t width = 0;
  for (const CommandInfo& c : commands()) width = std::max(width, c.name.size());
  for (const CommandInfo& c : commands()) {
    out << "  " << c.name << std::string(width - c.name.size() + 2, ' ') << c.summary << "\n";
  }
  out << "\nRun 'mvhr <command> --help' for a command's options. 'mvhr --version' prints the version.\n"
      << "Environment: MVHR_LOG_LEVEL=debug|info|warn|error (default info).\n";
}

// In a job of several ranks an error ends every rank (MPI_Abort) instead of leaving the others waiting in a
// collective. An error every rank meets (a config, a missing file) is reported once: the other ranks wait half a
// second before they speak, and rank 0's abort ends them first.
int fail(const std::string& who, const std::string& message, int status) {
  std::cout.flush();
  if (mvhr::mpi::size() > 1) {
    if (!mvhr::mpi::is_root()) std::this_thread::sleep_for(std::chrono::milliseconds(500));
    std::cerr << who << " (" << mvhr::mpi::rank_label() << "): " << message << "\n";
    std::cerr.flush();
    mvhr::mpi::abort(status);
  }
  std::cerr << who << ": " << message << "\n";
  return status;
}

// The commands that divide their work among the ranks of an MPI job; the others run in one process.
bool runs_on_ranks(std::string_view command) {
  return command == "train" || command == "infer" || command == "eval" || command == "sweep";
}

int run(const CommandInfo& cmd, const std::vector<std::string>& args) {
  const std::string who = "mvhr " + std::string(cmd.name);
  try {
    return cmd.run(args);
  } catch (const UsageError& e) {
    return fail(who, std::string(e.what()) + "\n(run '" + who + " --help' for usage)", 2);
  } catch (const mvhr::ConfigError& e) {
    return fail(who, e.what(), 2);
  } catch (const std::invalid_argument& e) {
    return fail(who, e.what(), 2);
  } catch (const std::runtime_error& e) {
    return fail(who, e.what(), 2);
  } catch (const std::exception& e) {
    return fail(who, std::string("internal error: ") + e.what(), 1);
  }
}

int dispatch(int argc, char** argv);

}  // namespace

int main(int argc, char** argv) {
  try {
    mvhr::mpi::init(argc, argv);
  } catch (const std::exception& e) {
    std::cerr << "mvhr: " << e.what() << "\n";
    return 2;
  }
  // The other ranks print only warnings and errors (unless MVHR_LOG_LEVEL says otherwise): rank 0 speaks for the job.
  if (mvhr::mpi::size() > 1 && !mvhr::mpi::is_root() && std::getenv("MVHR_LOG_LEVEL") == nullptr)
    mvhr::set_log_level(mvhr::LogLevel::kWarn);
  const int status = dispatch(argc, argv);
  std::cout.flush();
  // A stop after a checkpoint (130) happens on every rank at the same step: a normal end. Any other failure may
  // leave the other ranks in a collective: end them.
  if (status != 0 && status != 130 && mvhr::mpi::size() > 1) mvhr::mpi::abort(status);
  mvhr::mpi::finalize();
  return status;
}

namespace {
int dispatch(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty()) {
    print_overview(std::cerr);
    return 2;
  }
  const std::string first = args.front();
  if (first == "--help" || first == "-h" || (first == "help" && args.size() == 1)) {
    print_overview(std::cout);
    return 0;
  }
  if (first == "--version") {
    std::cout << "mvhr " << kVersion << "\n";
    return 0;
  }
  if (first == "help") {  // mvhr help <command>
    const CommandInfo* cmd = find_command(args[1]);
    if (cmd == nullptr) return fail("mvhr help", "unknown command '" + args[1] + "'", 2);
    return run(*cmd, {"--help"});
  }
  // OpenMP reads OMP_NUM_THREADS before any count of ours reaches it: bound it the same way.
  if (const char* env = std::getenv("OMP_NUM_THREADS"); env != nullptr && *env != '\0') {
    try {
      std::size_t used = 0;
      const long n = std::stol(env, &used);
      if (used != std::strlen(env) || n < 1 || n > mvhr::max_thread_count()) throw std::out_of_range("bound");
    } catch (const std::exception&) {
      return fail("mvhr",
                  "environment OMP_NUM_THREADS='" + std::string(env) + "': expected an integer in 1.." +
                      std::to_string(mvhr::max_thread_count()) + " (4 × the hardware threads)",
                  2);
    }
  }
  const CommandInfo* cmd = find_command(first);
  if (cmd == nullptr) {
    std::vector<std::string> names;
    for (const CommandInfo& c : commands()) names.emplace_back(c.name);
    const std::string near = closest_name(first, names);
    const std::string what = first.compare(0, 1, "-") == 0 ? "unknown option '" : "unknown command '";
    return fail("mvhr",
                what + first + "'" + (near.empty() ? "" : " (did you mean '" + near + "'?)") +
                    "; run 'mvhr --help' for the list of commands",
                2);
  }
  if (mvhr::mpi::size() > 1 && !runs_on_ranks(cmd->name))
    return fail(
        "mvhr " + std::string(cmd->name),
        "runs in one process, not on the " + std::to_string(mvhr::mpi::size()) +
            " ranks of this MPI job (train, infer, eval and sweep --run divide their work among ranks); start it "
            "without "
            "mpirun/srun",
        2);
  args.erase(args.begin());
  return run(*cmd, args);
}
}  // namespace
