// Data-parallel training under `mpirun -np 2` (the launcher CMake found, MVHR_MPIEXEC): two ranks train what one
// process with two data shards trains; reruns are bit-identical; --resume continues exactly and refuses another rank
// count; a rank that throws or dies ends the job quickly with the rank and the reason; rank 0 alone writes the run
// folder.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "autodiff/checkpoint.h"
#include "tests/apps/cli_fixture.h"

namespace mvhr::cli {
namespace {

using ::testing::HasSubstr;

class MpiTest : public CliTest {
 protected:
  void SetUp() override {
    CliTest::SetUp();
    mpiexec_ = MVHR_MPIEXEC;  // the launcher CMake found beside the MPI library
    ASSERT_TRUE(fs::exists(mpiexec_)) << mpiexec_ << ": not found (Debian: openmpi-bin, scripts/install-deps.sh)";
    data_ = (dir_ / "data").string();
    const Result r = run({"synth", "--out", data_, "synth.scenes=12", "synth.width=64", "synth.height=64",
                          "synth.stride=4", "synth.max_persons=2", "synth.geo_channels=4", "synth.pose_channels=4",
                          "synth.app_channels=4", "synth.split=[0.5, 0.25, 0.25]"});
    ASSERT_EQ(r.status, 0) << r.err;
  }

  // mpirun -np n [as root: --allow-run-as-root] --oversubscribe mvhr args...
  Result mpirun(int n, const std::vector<std::string>& args) {
    return run_program(mpiexec_, mpi_args(n, args), {"OMPI_MCA_rmaps_base_oversubscribe=1"});
  }
  std::vector<std::string> mpi_args(int n, const std::vector<std::string>& args) {
    std::vector<std::string> a = {"-np", std::to_string(n), "--oversubscribe"};
    if (::geteuid() == 0) a.push_back("--allow-run-as-root");
    a.push_back(binary_path());
    a.insert(a.end(), args.begin(), args.end());
    return a;
  }

  // A stage-1 config training in runs/<name>.
  std::string stage1(const std::string& name, int batch, int steps, int checkpoint_every = 0) {
    return write(name + ".yaml",
                 "stage: 1\nname: " + name + "\ndata:\n  dir: " + data_ +
                     "\nfusion:\n  sigma: 0.04\n  min_weight: 0.05\nhead:\n  hidden: [8]\n"
                     "train:\n  steps: " +
                     std::to_string(steps) + "\n  batch_size: " + std::to_string(batch) +
                     "\n  log_every: 1\n  threads: 1\n  checkpoint_every: " + std::to_string(checkpoint_every) +
                     "\n  out_dir: " + (dir_ / "runs").string() + "\nval_every: 0\n");
  }
  std::string run_dir(const std::string& name) { return (dir_ / "runs" / name).string(); }
  // A 2-rank stage-1 job that would train for long in runs/<name>, started (defined below).
  pid_t start_long_training(const std::string& name, std::size_t log_bytes, std::vector<pid_t>* rank1 = nullptr);

  // The per-step records of a run's log.jsonl (those with a loss).
  std::vector<nlohmann::json> steps(const std::string& name) {
    std::vector<nlohmann::json> out;
    std::ifstream in(run_dir(name) + "/log.jsonl");
    for (std::string line; std::getline(in, line);) {
      const nlohmann::json j = nlohmann::json::parse(line);
      if (j.contains("loss")) out.push_back(j);
    }
    return out;
  }

  // The largest |a − b| / (1 + |b|) over the checkpoints' parameters (their names must agree).
  static double parameter_gap(const std::string& a, const std::string& b) {
    const ad::Checkpoint A = ad::Checkpoint::load(a), B = ad::Checkpoint::load(b);
    double gap = 0;
    std::size_t compared = 0;
    for (const auto& [name, t] : A.tensors()) {
      EXPECT_TRUE(B.has(name)) << name;
      if (!B.has(name)) continue;
      const ad::CheckpointTensor& u = B.tensors().at(name);
      EXPECT_EQ(t.data.size(), u.data.size()) << name;
      if (t.dtype != ad::DType::kFloat32 || t.data.size() != u.data.size()) continue;
      for (std::size_t i = 0; i + 4 <= t.data.size(); i += 4) {
        float x, y;
        std::memcpy(&x, t.data.data() + i, 4);
        std::memcpy(&y, u.data.data() + i, 4);
        gap = std::max(gap, std::abs(double(x) - double(y)) / (1 + std::abs(double(y))));
        ++compared;
      }
    }
    EXPECT_GT(compared, 100u);
    return gap;
  }

  // Waits up to 60 s from `t0` for the launched job to end (its status in `wstatus`); true when it did. A job still
  // running then is killed, so that no test leaves it behind.
  static bool wait_for_job(pid_t job, std::chrono::steady_clock::time_point t0, int& wstatus) {
    pid_t done = 0;
    while ((done = ::waitpid(job, &wstatus, WNOHANG)) == 0 &&
           std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60))
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    if (done == job) return true;
    ::kill(job, SIGKILL);
    ::waitpid(job, &wstatus, 0);
    return false;
  }

  std::string mpiexec_, data_;
};

// One scene per rank and step: each parameter's gradient is the sum of two floats, which the rank-order sum in
// double rounds exactly as the single process's float addition does, so the runs agree to the bit.
TEST_F(MpiTest, TwoRanksTrainWhatOneProcessWithTwoShardsTrains) {
  Result r = mpirun(2, {"train", "--config", stage1("two", 1, 6)});
  ASSERT_EQ(r.status, 0) << r.err;
  r = run({"train", "--config", stage1("one", 1, 6), "--shards", "2"});
  ASSERT_EQ(r.status, 0) << r.err;
  const auto a = steps("two"), b = steps("one");
  ASSERT_EQ(a.size(), 6u);
  ASSERT_EQ(b.size(), 6u);
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i]["loss"].get<double>(), b[i]["loss"].get<double>()) << "step " << i + 1;
    EXPECT_EQ(a[i]["grad_norm"].get<double>(), b[i]["grad_norm"].get<double>()) << "step " << i + 1;
  }
  EXPECT_EQ(parameter_gap(run_dir("two") + "/checkpoint.ckpt", run_dir("one") + "/checkpoint.ckpt"), 0.0);
  // Not the single process of one shard: the shards draw other batches.
  r = run({"train", "--config", stage1("plain", 2, 6)});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_GT(parameter_gap(run_dir("two") + "/checkpoint.ckpt", run_dir("plain") + "/checkpoint.ckpt"), 1e-6);
  const nlohmann::json prov = nlohmann::json::parse(read_file(run_dir("two") + "/provenance.json"));
  EXPECT_EQ(prov.at("ranks"), 2);
  EXPECT_THAT(r.out + read_file(run_dir("two") + "/report.md"), HasSubstr("stage 1"));
}

// Three scenes per rank: the sums' order differs from the single process's (a rank's partial sum, then the ranks),
// so the runs agree to float rounding.
TEST_F(MpiTest, LargerBatchesAgreeWithOneProcessToRounding) {
  Result r = mpirun(2, {"train", "--config", stage1("two", 3, 5)});
  ASSERT_EQ(r.status, 0) << r.err;
  r = run({"train", "--config", stage1("one", 3, 5), "--shards", "2"});
  ASSERT_EQ(r.status, 0) << r.err;
  const auto a = steps("two"), b = steps("one");
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i)
    EXPECT_NEAR(a[i]["loss"].get<double>(), b[i]["loss"].get<double>(), 1e-6 * std::abs(b[i]["loss"].get<double>()));
  EXPECT_LT(parameter_gap(run_dir("two") + "/checkpoint.ckpt", run_dir("one") + "/checkpoint.ckpt"), 1e-5);
}

TEST_F(MpiTest, RerunsAreBitIdentical) {
  for (const char* name : {"a", "b"}) {
    const Result r = mpirun(2, {"train", "--config", stage1(name, 2, 5)});
    ASSERT_EQ(r.status, 0) << r.err;
  }
  const auto a = steps("a"), b = steps("b");
  ASSERT_EQ(a.size(), 5u);
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i]["loss"].get<double>(), b[i]["loss"].get<double>());
  EXPECT_EQ(parameter_gap(run_dir("a") + "/checkpoint.ckpt", run_dir("b") + "/checkpoint.ckpt"), 0.0);
}

// Stopped after 3 steps and resumed on 2 ranks: the same parameters as an unbroken run. One process refuses the
// checkpoint of 2 ranks, naming both counts; with --shards 2 it continues it.
TEST_F(MpiTest, ResumeContinuesExactlyAndRefusesAnotherRankCount) {
  Result r = mpirun(2, {"train", "--config", stage1("whole", 2, 6)});
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string broken = stage1("broken", 2, 6);
  r = mpirun(2, {"train", "--config", broken, "--stop-after", "3"});
  ASSERT_EQ(r.status, 130) << r.err;
  r = run({"train", "--config", broken, "--resume"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("2 data shard(s)"));
  EXPECT_THAT(r.err, HasSubstr("mpirun -np 2"));
  r = mpirun(2, {"train", "--config", broken, "--resume"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(parameter_gap(run_dir("whole") + "/checkpoint.ckpt", run_dir("broken") + "/checkpoint.ckpt"), 0.0);
  // A 2-rank checkpoint continued by one process of two shards.
  const std::string moved = stage1("moved", 2, 6);
  r = mpirun(2, {"train", "--config", moved, "--stop-after", "3"});
  ASSERT_EQ(r.status, 130) << r.err;
  r = run({"train", "--config", moved, "--resume", "--shards", "2"});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_LT(parameter_gap(run_dir("whole") + "/checkpoint.ckpt", run_dir("moved") + "/checkpoint.ckpt"), 1e-5);
}

// A scene of rank 1's shard is broken: rank 1 throws while loading, and the job ends at once, non-zero, with the
// rank and the file, reported once. A bad config, which every rank meets, is reported once too.
TEST_F(MpiTest, ARankThatThrowsEndsTheJobWithItsReason) {
  const nlohmann::json splits = nlohmann::json::parse(read_file(data_ + "/splits.json"));
  const std::string scene = splits["train"][1].get<std::string>();  // the second training scene: shard 1
  write_file_atomic(data_ + "/" + scene + "/cameras.json", std::string_view("{ not json"));
  const auto t0 = std::chrono::steady_clock::now();
  Result r = mpirun(2, {"train", "--config", stage1("t", 1, 4)});
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_NE(r.status, 0);
  EXPECT_LT(secs, 30);
  EXPECT_THAT(r.err, HasSubstr("rank 1/2"));
  EXPECT_THAT(r.err, HasSubstr(scene + "/cameras.json"));
  std::size_t reports = 0;
  for (std::size_t at = r.err.find("mvhr train ("); at != std::string::npos; at = r.err.find("mvhr train (", at + 1))
    ++reports;
  EXPECT_EQ(reports, 1u) << r.err;
  r = mpirun(2, {"train", "--config", write("bad.yaml", "stage: 1\nloss:\n  lambda_msk: 2\n")});
  EXPECT_NE(r.status, 0);
  EXPECT_THAT(r.err, HasSubstr("loss.lambda_msk"));
  reports = 0;
  for (std::size_t at = r.err.find("loss.lambda_msk"); at != std::string::npos;
       at = r.err.find("loss.lambda_msk", at + 1))
    ++reports;
  EXPECT_EQ(reports, 1u) << r.err;
}

// A pipeline (stages 1–3) on 2 ranks trains what one process of 2 shards trains; then mvhr infer and mvhr eval on 2
// ranks divide the scenes and give the single process's metrics.json.
TEST_F(MpiTest, PipelineInferAndEvalOnTwoRanksMatchOneProcess) {
  auto pipeline = [&](const std::string& runs) {
    const std::string common =
        "  data:\n    dir: " + data_ + "\n  train:\n    steps: 4\n    threads: 1\n    out_dir: " + runs + "\n";
    return write(fs::path(runs).filename().string() + ".yaml", tiny_pipeline_yaml(common, {"p1", "p2", "p3"}));
  };
  const std::string two = (dir_ / "two").string(), one = (dir_ / "one").string();
  Result r = mpirun(2, {"train", "--config", pipeline(two)});
  ASSERT_EQ(r.status, 0) << r.err;
  r = run({"train", "--config", pipeline(one), "--shards", "2"});
  ASSERT_EQ(r.status, 0) << r.err;
  for (const char* stage : {"p1", "p2", "p3"})
    EXPECT_EQ(parameter_gap(two + "/" + stage + "/checkpoint.ckpt", one + "/" + stage + "/checkpoint.ckpt"), 0.0)
        << stage;
  // Stage 3 read its scenes from the cache and balanced its shards by persons; stage 1 shards k mod 2. The log's
  // record of the loop's end names the layout and every rank's time in the reductions.
  for (const auto& [stage, layout] : {std::pair{"p1", "modulo"}, std::pair{"p3", "balanced"}}) {
    const std::string log = read_file(two + "/" + stage + "/log.jsonl");
    const std::size_t at = log.rfind("\n", log.find("\"peak_rss_mb_per_rank\""));
    ASSERT_NE(log.find("\"peak_rss_mb_per_rank\""), std::string::npos) << log;
    const nlohmann::json last = nlohmann::json::parse(log.substr(at + 1, log.find('\n', at + 1) - at - 1));
    ASSERT_TRUE(last.contains("data_layout") && last.contains("reduce_s_per_rank")) << last.dump();
    EXPECT_EQ(last.at("data_layout"), layout) << stage;
    ASSERT_EQ(last.at("reduce_s_per_rank").size(), 2u) << last.dump();
  }
  // Stages 1 and 2 divided their evaluations between the ranks too: the same records (the token scores, the
  // identities and purity pooled in the split's order) and both ranks' prediction folders.
  EXPECT_EQ(nlohmann::json::parse(read_file(two + "/p1/human_confidence.json")),
            nlohmann::json::parse(read_file(one + "/p1/human_confidence.json")));
  EXPECT_EQ(read_file(two + "/p1/human_confidence.md"), read_file(one + "/p1/human_confidence.md"));
  nlohmann::json aa = nlohmann::json::parse(read_file(two + "/p2/association.json"));
  nlohmann::json ab = nlohmann::json::parse(read_file(one + "/p2/association.json"));
  EXPECT_EQ(aa["scenes"], 3);
  for (nlohmann::json* m : {&aa, &ab}) (*m)["provenance"].erase("config_hash");  // (the configs' out_dir differ)
  EXPECT_EQ(aa, ab);
  for (const auto& e : fs::directory_iterator(one + "/p2/predictions"))
    EXPECT_TRUE(fs::exists(two + "/p2/predictions/" + e.path().filename().string())) << e.path();
  // Stage 3's own evaluation divided its scenes between the ranks: the same figures as the single process's.
  nlohmann::json ma = nlohmann::json::parse(read_file(two + "/p3/metrics.json"));
  nlohmann::json mb = nlohmann::json::parse(read_file(one + "/p3/metrics.json"));
  EXPECT_EQ(ma["provenance"]["scenes"], 3);
  for (nlohmann::json* m : {&ma, &mb}) {
    (*m)["provenance"].erase("predictions");
    m->erase("seconds_per_scene");
  }
  EXPECT_EQ(ma, mb);
  EXPECT_THAT(read_file(two + "/p3/metrics.md"), HasSubstr("means over the 3 scenes"));
  const std::string cfg = one + "/p3/config.yaml", ck = one + "/p3/checkpoint.ckpt";
  r = mpirun(2, {"infer", "--config", cfg, "--checkpoint", ck, "--dataset", data_, "--out", (dir_ / "pa").string()});
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("infer: 3 scenes"));
  r = run({"infer", "--config", cfg, "--checkpoint", ck, "--dataset", data_, "--out", (dir_ / "pb").string()});
  ASSERT_EQ(r.status, 0) << r.err;
  for (const char* s : {"pa", "pb"}) {
    const std::string pred = (dir_ / s).string();
    r = (s[1] == 'a' ? mpirun(2, {"eval", "--pred", pred, "--gt", data_, "--out", pred + "/metrics.json"})
                     : run({"eval", "--pred", pred, "--gt", data_, "--out", pred + "/metrics.json"}));
    ASSERT_EQ(r.status, 0) << r.err;
  }
  nlohmann::json a = nlohmann::json::parse(read_file((dir_ / "pa/metrics.json").string()));
  nlohmann::json b = nlohmann::json::parse(read_file((dir_ / "pb/metrics.json").string()));
  EXPECT_EQ(a["provenance"]["scenes"], 3);
  for (nlohmann::json* m : {&a, &b}) {  // what may differ: where the files are and how long inference took
    (*m)["provenance"].erase("predictions");
    m->erase("seconds_per_scene");
  }
  EXPECT_EQ(a, b);
}

// A sweep's runs on 2 ranks (what --emit-jobs --ranks 2 writes): the shared stages train on both ranks, the run's
// inference and evaluation divide the scenes; the ablation without the unified space too. A sweep without --run
// refuses several ranks.
TEST_F(MpiTest, SweepRunsOnTwoRanksAndEmitsMultiRankJobs) {
  const std::string synth = write("synth.yaml", tiny_synth_yaml(6));
  const std::string base =
      write("base.yaml", "synth: " + synth + "\n" + tiny_pipeline_yaml("  train:\n    steps: 3\n"));
  const std::string out = (dir_ / "sw").string();
  const std::string sweep = write("sweep.yaml", "base: " + base + "\nout: " + out +
                                                    "\nthreads: 1\nvariants:\n  full: {}\n"
                                                    "  no_unified: {stage3.ablation: no_unified}\n");
  Result r = mpirun(2, {"sweep", "--config", sweep, "--run", "full_seed0"});
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("full_seed0 finished on 2 ranks"));
  r = mpirun(2, {"sweep", "--config", sweep, "--run", "no_unified_seed0"});
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  for (const char* run : {"full_seed0", "no_unified_seed0"})
    for (const char* f : {"metrics.json", "association.json", "human_confidence.json", "sweep_run.json"})
      EXPECT_TRUE(fs::exists(dir_ / "sw" / run / f)) << run << "/" << f;
  r = run({"sweep", "--config", sweep});  // one process: everything is done
  ASSERT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("0 tasks run, 7 already done, 0 failed"));
  r = mpirun(2, {"sweep", "--config", sweep});
  EXPECT_NE(r.status, 0);
  EXPECT_THAT(r.err, HasSubstr("--run NAME or --task ID"));
  const std::string jobs = (dir_ / "jobs.txt").string();
  r = run({"sweep", "--config", sweep, "--emit-jobs", jobs, "--ranks", "2"});
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string list = read_file(jobs), slurm = read_file(jobs + ".slurm");
  EXPECT_EQ(list.rfind("mpirun -np 2 ", 0), 0u) << list;
  EXPECT_THAT(list, HasSubstr("--run no_unified_seed0"));
  EXPECT_THAT(slurm, HasSubstr("#SBATCH --ntasks=2"));
  EXPECT_THAT(slurm, HasSubstr("srun -n 2 "));
  r = run({"sweep", "--config", sweep, "--ranks", "2"});
  EXPECT_EQ(r.status, 2);
  EXPECT_THAT(r.err, HasSubstr("--ranks is for --emit-jobs"));
}

// The pids of the mvhr processes that `job` (the launcher) started as its rank `rank` (its children whose
// environment names the rank; other tests' jobs may run beside this one).
std::vector<pid_t> ranks_with(int rank, pid_t job) {
  std::vector<pid_t> out;
  for (const auto& e : fs::directory_iterator("/proc")) {
    const std::string name = e.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream status(e.path() / "status");
    pid_t parent = -1;
    for (std::string line; std::getline(status, line);)
      if (line.rfind("PPid:", 0) == 0) parent = pid_t(std::stol(line.substr(5)));
    if (parent != job) continue;
    std::ifstream in(e.path() / "environ", std::ios::binary);
    const std::string env((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (env.find(std::string("OMPI_COMM_WORLD_RANK=") + std::to_string(rank) + '\0') != std::string::npos)
      out.push_back(pid_t(std::stol(name)));
  }
  return out;
}

// MpiTest::start_long_training: returns the launcher's pid once the job's log
// holds `log_bytes` (or after 60 s), and with `rank1` the pids of rank 1 (found by then).
pid_t MpiTest::start_long_training(const std::string& name, std::size_t log_bytes, std::vector<pid_t>* rank1) {
  const pid_t job = start_program(mpiexec_, mpi_args(2, {"train", "--config", stage1(name, 1, 200000, 0)}),
                                  {"OMPI_MCA_rmaps_base_oversubscribe=1"});
  if (job <= 0) return job;
  const std::string log = run_dir(name) + "/log.jsonl";
  for (int i = 0; i < 600 && ((rank1 && rank1->empty()) || !fs::exists(log) || fs::file_size(log) < log_bytes); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (rank1) *rank1 = ranks_with(1, job);
  }
  return job;
}

// Rank 1 killed mid-training (SIGKILL: no handler, no MPI_Abort): the launcher ends the job, non-zero, within
// seconds, instead of rank 0 waiting for it in the next reduction.
TEST_F(MpiTest, AKilledRankEndsTheJob) {
  std::vector<pid_t> victims;
  const pid_t job = start_long_training("long", 200, &victims);
  ASSERT_GT(job, 0);
  const std::string log = run_dir("long") + "/log.jsonl";
  ASSERT_EQ(victims.size(), 1u) << "rank 1 not found";
  const std::vector<pid_t> survivor = ranks_with(0, job);
  ASSERT_EQ(survivor.size(), 1u) << "rank 0 not found";
  ASSERT_TRUE(fs::exists(log)) << "training did not start";
  const auto t0 = std::chrono::steady_clock::now();
  ::kill(victims[0], SIGKILL);
  int wstatus = 0;
  const bool done = wait_for_job(job, t0, wstatus);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(done) << "the job was still running " << secs << " s after its rank 1 was killed";
  EXPECT_LT(secs, 20);
  EXPECT_FALSE(WIFEXITED(wstatus) && WEXITSTATUS(wstatus) == 0);
  bool gone = false;  // rank 0 ended with the job (its pid is free, or a zombie nobody waits for)
  for (int i = 0; i < 100 && !gone; ++i) {
    std::ifstream st("/proc/" + std::to_string(survivor[0]) + "/stat");
    std::string stat;
    std::getline(st, stat);
    gone = !st || stat.find(") Z") != std::string::npos;
    if (!gone) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_TRUE(gone) << "rank 0 (pid " << survivor[0] << ") outlived the job";
}

// Ctrl-C on the launcher: mpirun passes SIGINT to every rank, every rank stops at the same step (a stop on any
// rank stops all) and rank 0 writes one checkpoint; the job ends within seconds, the ranks with status 130.
TEST_F(MpiTest, CtrlCOnTheLauncherStopsEveryRankAtOneStepWithACheckpoint) {
  const pid_t job = start_long_training("stopped", 400);
  ASSERT_GT(job, 0);
  const std::string log = run_dir("stopped") + "/log.jsonl";
  ASSERT_TRUE(fs::exists(log)) << "training did not start";
  const auto t0 = std::chrono::steady_clock::now();
  ::kill(job, SIGINT);
  int wstatus = 0;
  const bool done = wait_for_job(job, t0, wstatus);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(done) << "the job was still running " << secs << " s after Ctrl-C";
  EXPECT_LT(secs, 20);
  const std::string err = read_file((dir_ / "stderr.txt").string());
  // Every rank that says where it stopped names the same step, and the checkpoint is there.
  std::set<long> stopped_at;
  for (std::size_t p = 0; (p = err.find("interrupted at step ", p)) != std::string::npos; p += 20)
    stopped_at.insert(std::stol(err.substr(p + 20)));
  ASSERT_EQ(stopped_at.size(), 1u) << err;
  EXPECT_GT(*stopped_at.begin(), 0);
  EXPECT_TRUE(fs::exists(run_dir("stopped") + "/checkpoint.ckpt")) << err;
  EXPECT_FALSE(WIFEXITED(wstatus) && WEXITSTATUS(wstatus) == 0) << "a stopped run is not a finished one";
}

// A stop signal on one rank alone (rank 1: it neither logs nor writes) stops both at one step: the request travels
// with the step's reduction, rank 0 writes the checkpoint of that step and says so, and the job ends within seconds.
TEST_F(MpiTest, AStopOnOneRankStopsEveryRankAtOneStep) {
  std::vector<pid_t> rank1;
  const pid_t job = start_long_training("one_stop", 400, &rank1);
  ASSERT_GT(job, 0);
  const std::string log = run_dir("one_stop") + "/log.jsonl";
  ASSERT_EQ(rank1.size(), 1u) << "rank 1 not found";
  ASSERT_TRUE(fs::exists(log)) << "training did not start";
  const auto t0 = std::chrono::steady_clock::now();
  ::kill(rank1[0], SIGINT);
  int wstatus = 0;
  const bool done = wait_for_job(job, t0, wstatus);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(done) << "the job was still running " << secs << " s after rank 1 was asked to stop";
  EXPECT_LT(secs, 20);
  const std::string err = read_file((dir_ / "stderr.txt").string());
  const std::size_t at = err.find("interrupted at step ");
  ASSERT_NE(at, std::string::npos) << "rank 0 did not stop: " << err;
  const long step = std::stol(err.substr(at + 20));
  EXPECT_GT(step, 0);
  EXPECT_EQ(ad::load_trainer_state(ad::Checkpoint::load(run_dir("one_stop") + "/checkpoint.ckpt")).step, step) << err;
}

// Commands that do not divide their work run in one process only; rank 0 alone writes the run folder.
TEST_F(MpiTest, OtherCommandsRefuseSeveralRanks) {
  const Result r = mpirun(2, {"synth", "--out", (dir_ / "d2").string(), "synth.scenes=2"});
  EXPECT_NE(r.status, 0);
  EXPECT_THAT(r.err, HasSubstr("runs in one process"));
  EXPECT_FALSE(fs::exists(dir_ / "d2"));
}

}  // namespace
}  // namespace mvhr::cli
