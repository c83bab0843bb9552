// mvhr sweep: variants × seeds over a base pipeline config (train/sweep.h), each dataset and stage trained once and
// cached by its config hash, then inference + eval per run and a report over the runs.
#include <fcntl.h>
#include <spawn.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <thread>

#include "apps/args.h"
#include "apps/commands.h"
#include "report/report.h"
#include "train/run_dir.h"
#include "train/sweep.h"
#include "util/atomic_file.h"
#include "util/mpi.h"

extern char** environ;

namespace mvhr::cli {

namespace {

namespace fs = std::filesystem;
using train::SweepPlan;
using train::SweepTask;

double now_s() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

std::string program_path() {
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("mvhr") : self.string();
}

std::string file_key(const std::string& id) {
  std::string s = id;
  std::replace(s.begin(), s.end(), ':', '_');
  return s;
}

// An exclusive lock on <cache>/locks/<task>.lock for as long as it lives (flock: released if the process dies), so
// runs launched separately (--run, a cluster array) never train a shared stage twice at once.
class TaskLock {
 public:
  TaskLock(const SweepPlan& plan, const SweepTask& t) {
    const std::string dir = plan.spec.cache + "/locks";
    fs::create_directories(dir);
    const std::string path = dir + "/" + file_key(t.id) + ".lock";
    fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0) throw std::runtime_error(path + ": cannot open the lock file");
    if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      std::cout << "sweep: " << t.id << " is running elsewhere; waiting for it\n" << std::flush;
      ::flock(fd_, LOCK_EX);
    }
  }
  ~TaskLock() {
    if (fd_ >= 0) ::close(fd_);
  }
  TaskLock(const TaskLock&) = delete;
  TaskLock& operator=(const TaskLock&) = delete;

 private:
  int fd_ = -1;
};

std::string describe(const SweepTask& t) {
  std::string runs;
  for (std::size_t i = 0; i < t.runs.size() && i < 4; ++i) runs += (i ? ", " : "") + t.runs[i];
  if (t.runs.size() > 4) runs += ", +" + std::to_string(t.runs.size() - 4);
  return t.id + " (" + runs + ")";
}

// Runs one task's commands in this process; the exit status (0, or the failing command's). In a job of several
// ranks (mpirun -np N mvhr sweep --run NAME / --task ID) rank 0 takes the task's lock, judges whether it is done
// and readies its folders, and tells the others; every rank then runs the commands that divide their work among
// ranks (train, infer, eval), rank 0 alone the others (synth), and rank 0 records the task as finished.
int run_task_here(const SweepPlan& plan, const SweepTask& t) {
  std::optional<TaskLock> lock;
  std::vector<std::vector<std::string>> cmds;
  bool done = false;
  if (mpi::is_root()) {
    lock.emplace(plan, t);
    done = train::task_done(plan, t);
    if (!done) cmds = train::task_commands(t);
  }
  if (mpi::size() > 1) {  // rank 0's verdict and commands, to the others
    const std::string decided = mpi::broadcast(done ? std::string("done") : nlohmann::json(cmds).dump());
    done = decided == "done";
    if (!done) cmds = nlohmann::json::parse(decided).get<std::vector<std::vector<std::string>>>();
  }
  if (done) return 0;
  const double t0 = now_s();
  for (const std::vector<std::string>& cmd : cmds) {
    const CommandInfo* c = find_command(cmd[0]);
    if (c == nullptr) throw std::logic_error("sweep: unknown command " + cmd[0]);
    if (mpi::is_root()) {
      std::cout << "sweep: mvhr";
      for (const std::string& a : cmd) std::cout << " " << a;
      std::cout << "\n" << std::flush;
    }
    const bool on_ranks = cmd[0] == "train" || cmd[0] == "infer" || cmd[0] == "eval";
    int rc = 0;
    if (on_ranks || mpi::is_root()) rc = c->run(std::span<const std::string>(cmd.data() + 1, cmd.size() - 1));
    if (!on_ranks) rc = int(std::llround(mpi::max(double(rc))));  // the others wait for rank 0's command
    if (rc != 0) return rc;
  }
  if (mpi::is_root()) train::finish_task(plan, t, now_s() - t0);
  mpi::barrier();
  return 0;
}

// The tasks a set of runs needs, dependencies first.
std::vector<const SweepTask*> tasks_for(const SweepPlan& plan, const std::set<std::string>& runs) {
  std::vector<const SweepTask*> out;
  for (const SweepTask& t : plan.tasks)
    if (std::any_of(t.runs.begin(), t.runs.end(), [&](const std::string& r) { return runs.count(r) > 0; }))
      out.push_back(&t);
  return out;
}

std::string tail_of(const std::string& path, int lines) {
  std::ifstream in(path);
  std::vector<std::string> all;
  for (std::string l; std::getline(in, l);) all.push_back(l);
  std::string s;
  for (std::size_t i = all.size() > std::size_t(lines) ? all.size() - lines : 0; i < all.size(); ++i)
    s += "    " + all[i] + "\n";
  return s;
}

struct Outcome {
  int done = 0, skipped = 0, failed = 0;
  bool interrupted = false;
};

// Up to `jobs` tasks at once, each a child process `mvhr sweep --config S --task ID` (a fresh process per task:
// its timing and peak memory are its own). With one job at a time the child writes to this terminal; with more,
// each logs to <cache>/logs/<task>.log.
Outcome run_tasks(const SweepPlan& plan, const std::vector<const SweepTask*>& tasks, int jobs) {
  Outcome o;
  const train::StopSignal stop;  // Ctrl-C reaches the children too; they checkpoint, this waits for them
  const std::string self = program_path(), logs = plan.spec.cache + "/logs";
  fs::create_directories(logs);
  std::set<std::string> done, failed;
  std::map<pid_t, std::pair<const SweepTask*, double>> running;
  std::vector<const SweepTask*> pending;
  for (const SweepTask* t : tasks) {
    if (train::task_done(plan, *t)) {
      done.insert(t->id);
      ++o.skipped;
    } else {
      pending.push_back(t);
    }
  }
  const std::size_t total = pending.size();
  std::size_t started = 0;
  const std::string omp = "OMP_NUM_THREADS=" + std::to_string(plan.spec.threads);
  std::vector<std::string> env_s = {omp};
  for (char** e = environ; *e; ++e)
    if (std::string_view(*e).rfind("OMP_NUM_THREADS=", 0) != 0) env_s.push_back(*e);
  std::vector<char*> envp;
  for (std::string& s : env_s) envp.push_back(s.data());
  envp.push_back(nullptr);
  while (!pending.empty() || !running.empty()) {
    // Tasks whose dependencies failed fail too; ready ones start while there is room.
    for (auto it = pending.begin(); it != pending.end();) {
      const SweepTask* t = *it;
      if (std::any_of(t->deps.begin(), t->deps.end(), [&](const std::string& d) { return failed.count(d) > 0; })) {
        failed.insert(t->id);
        ++o.failed;
        std::cout << "sweep: skipped " << t->id << ": a task it needs failed\n";
        it = pending.erase(it);
        continue;
      }
      const bool ready =
          std::all_of(t->deps.begin(), t->deps.end(), [&](const std::string& d) { return done.count(d) > 0; });
      if (!ready || int(running.size()) >= jobs || stop.requested() || o.interrupted) {
        ++it;
        continue;
      }
      const std::string log = logs + "/" + file_key(t->id) + ".log";
      std::vector<std::string> argv_s = {self, "sweep", "--config", plan.spec.source};
      argv_s.insert(argv_s.end(), plan.spec.cli_args.begin(), plan.spec.cli_args.end());
      argv_s.insert(argv_s.end(), {"--task", t->id});
      std::vector<char*> argv;
      for (std::string& s : argv_s) argv.push_back(s.data());
      argv.push_back(nullptr);
      posix_spawn_file_actions_t fa;
      posix_spawn_file_actions_init(&fa);
      if (jobs > 1) {
        posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
        posix_spawn_file_actions_adddup2(&fa, 1, 2);
      }
      pid_t pid = 0;
      const int rc = posix_spawn(&pid, self.c_str(), &fa, nullptr, argv.data(), envp.data());
      posix_spawn_file_actions_destroy(&fa);
      if (rc != 0) throw std::runtime_error("sweep: cannot start " + self + ": " + std::strerror(rc));
      running[pid] = {t, now_s()};
      ++started;
      std::cout << "sweep: [" << started << "/" << total << "] started " << describe(*t)
                << (jobs > 1 ? " (log " + log + ")" : std::string()) << "\n"
                << std::flush;
      it = pending.erase(it);
    }
    if (running.empty()) {  // nothing can change any more: done, stopped, or left waiting on an interrupted task
      if (!pending.empty() && !stop.requested() && !o.interrupted) {
        o.failed += int(pending.size());
        std::cerr << "sweep: " << pending.size() << " tasks could not start: a task they need did not finish\n";
      }
      break;
    }
    int ws = 0;
    const pid_t pid = ::waitpid(-1, &ws, 0);
    if (pid < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error(std::string("sweep: waitpid: ") + std::strerror(errno));
    }
    auto it = running.find(pid);
    if (it == running.end()) continue;
    const auto [t, t0] = it->second;
    running.erase(it);
    const int rc = WIFEXITED(ws) ? WEXITSTATUS(ws) : 128 + WTERMSIG(ws);
    if (rc == 0) {
      done.insert(t->id);
      ++o.done;
      std::cout << "sweep: done " << t->id << " in " << int(now_s() - t0) << " s\n" << std::flush;
    } else if (rc == 130 || stop.requested()) {
      o.interrupted = true;
      std::cout << "sweep: " << t->id << " interrupted (checkpointed; rerun the sweep to continue)\n";
    } else {
      failed.insert(t->id);
      ++o.failed;
      const std::string log = logs + "/" + file_key(t->id) + ".log";
      std::cerr << "sweep: " << t->id << " FAILED (exit status " << rc << ")";
      if (jobs > 1) std::cerr << "; end of " << log << ":\n" << tail_of(log, 12);
      std::cerr << "\n";
    }
  }
  if (stop.requested()) o.interrupted = true;
  return o;
}

}  // namespace

int cmd_sweep(std::span<const std::string> args) {
  ArgParser p("mvhr sweep",
              "Runs a sweep file (configs/sweeps/*.yaml): named variants (overrides of the base pipeline config,\n"
              "synth.* included) × seeds. Each distinct dataset is generated once and each distinct stage trained\n"
              "once, cached under <cache> by the hash of its config (variants that agree up to a stage share it);\n"
              "then per run <out>/<variant>_seed<S>/: inference on the evaluation test split, eval (metrics.json),\n"
              "the stages' reports, sweep_run.json; finally <out>/report.md over the runs. Finished tasks are\n"
              "skipped, so a killed sweep continues where it stopped. Every task runs as its own process with the\n"
              "sweep's `threads`.");
  p.required_option("config", "FILE", "the sweep file")
      .option("base", "FILE", "another base pipeline config than the sweep file's (e.g. configs/sweeps/demo_base.yaml)")
      .option("out", "DIR", "another output folder than the sweep file's (its cache too, unless the file sets one)")
      .option("cache", "DIR", "another cache folder than the sweep file's")
      .option("jobs", "N", "tasks at once (default: cores / threads); each is a child process logging to <cache>/logs")
      .option("run", "NAME",
              "only this run (and the tasks it needs), one task at a time; runs started separately "
              "share stages through lock files")
      .option("task", "ID", "only this task, in this process (what the sweep starts for each task)")
      .option("emit-jobs", "FILE",
              "write one command per run to FILE (GNU parallel) and FILE.slurm (a Slurm array "
              "script), then exit")
      .option("ranks", "N",
              "with --emit-jobs: each run on N MPI ranks (mpirun -np N in FILE, srun -n N with --ntasks=N in "
              "FILE.slurm)")
      .flag("dry-run", "print the plan (runs, tasks, which are done) as JSON and exit")
      .flag("no-report", "do not write <out>/report.md at the end");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  train::SweepSpec spec = train::load_sweep(a.get("config"));
  if (auto b = a.get_optional("base")) {
    spec.base = *b;
    spec.cli_args.insert(spec.cli_args.end(), {"--base", *b});
  }
  if (auto o = a.get_optional("out")) {
    spec.out = *o;
    spec.cli_args.insert(spec.cli_args.end(), {"--out", *o});
  }
  if (auto c = a.get_optional("cache")) {
    spec.cache = *c;
    spec.cli_args.insert(spec.cli_args.end(), {"--cache", *c});
  }
  const SweepPlan plan = train::plan_sweep(spec);
  if (a.flag("dry-run")) {
    std::cout << train::describe_plan(plan).dump(1) << "\n";
    return 0;
  }
  if (mpi::is_root()) train::write_task_configs(plan);
  mpi::barrier();
  if (a.has("ranks") && !a.has("emit-jobs")) throw UsageError("--ranks is for --emit-jobs");
  if (mpi::size() > 1 && !a.has("run") && !a.has("task"))
    throw UsageError(
        "on several MPI ranks a sweep runs one --run NAME or --task ID (mvhr sweep --emit-jobs FILE "
        "--ranks N writes such commands)");
  if (auto f = a.get_optional("emit-jobs")) {
    int ranks = 1;
    if (a.has("ranks")) {
      const long long n = a.get_int("ranks");
      if (n < 1 || n > 4096) throw UsageError("--ranks " + a.get("ranks") + ": expected an integer in 1..4096");
      ranks = int(n);
    }
    train::emit_jobs(plan, *f, program_path(), ranks);
    std::cout << "sweep: " << plan.runs.size() << " runs: " << *f << " (GNU parallel: parallel -j J < " << *f << "), "
              << *f << ".slurm (sbatch " << *f << ".slurm)\n";
    return 0;
  }
  if (auto id = a.get_optional("task")) {
    const SweepTask& t = plan.task(*id);
    for (const std::string& d : t.deps)
      if (!train::task_done(plan, plan.task(d)))
        throw std::runtime_error("sweep: task " + *id + " needs " + d + ", which has not finished");
    return run_task_here(plan, t);
  }
  std::set<std::string> runs;
  if (auto r = a.get_optional("run")) {
    runs.insert(plan.run(*r).name);
  } else {
    for (const train::SweepRun& r : plan.runs) runs.insert(r.name);
  }
  const std::vector<const SweepTask*> tasks = tasks_for(plan, runs);
  if (mpi::size() > 1) {  // --run NAME on several ranks: its tasks in order, in this job (no child processes)
    for (const SweepTask* t : tasks)
      if (const int rc = run_task_here(plan, *t); rc != 0) return rc;
    if (mpi::is_root())
      std::cout << "sweep: " << *a.get_optional("run") << " finished on " << mpi::size() << " ranks\n";
    return 0;
  }
  const int cores = int(std::max(1u, std::thread::hardware_concurrency()));
  int jobs = a.has("jobs") ? int(a.get_int("jobs")) : std::max(1, cores / spec.threads);
  if (jobs < 1) throw UsageError("--jobs must be at least 1");
  if (a.has("run")) jobs = 1;
  if (jobs * spec.threads > cores)
    std::cerr << "sweep: warning: " << jobs << " jobs × " << spec.threads << " threads on " << cores
              << " cores: oversubscribed OpenMP runs much slower (lower --jobs or the sweep's threads)\n";
  std::cout << "sweep: " << plan.runs.size() << " runs, " << tasks.size() << " tasks (" << spec.threads
            << " threads each, " << jobs << " at once); cache " << plan.spec.cache << "\n"
            << std::flush;
  const double t0 = now_s();
  const Outcome o = run_tasks(plan, tasks, jobs);
  std::cout << "sweep: " << o.done << " tasks run, " << o.skipped << " already done, " << o.failed << " failed, "
            << int(now_s() - t0) << " s\n";
  if (o.interrupted) {
    std::cout << "sweep: interrupted; rerun the same command to continue\n";
    return 130;
  }
  std::vector<std::string> finished;
  for (const train::SweepRun& r : plan.runs)
    if (runs.count(r.name) && train::task_done(plan, plan.task("run:" + r.name))) finished.push_back(r.dir);
  if (!a.flag("no-report") && !finished.empty() && !a.has("run")) {
    const std::string md = spec.out + "/report.md";
    const report::ReportFiles rf = report::write_report(finished, md);
    std::cout << "sweep: report over " << rf.runs << " runs: " << md << "\n";
  }
  return o.failed > 0 ? 1 : 0;
}

}  // namespace mvhr::cli
