#include "util/mpi.h"

#include <chrono>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <thread>

#ifdef MVHR_HAVE_MPI
#include <mpi.h>
#endif

namespace mvhr::mpi {

namespace {

int g_rank = 0, g_size = 1;
bool g_started = false;

// The variables a launcher sets in the processes it starts.
bool launched_by_mpi() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS"})
    if (const char* e = std::getenv(v); e != nullptr && *e != '\0') return true;
  // srun starts MPI programs through PMI/PMIx (which set the above); a bare step of several tasks without it would
  // give N independent runs writing one folder.
  const char* tasks = std::getenv("SLURM_NTASKS");
  return std::getenv("SLURM_STEP_ID") != nullptr && tasks != nullptr && std::atoi(tasks) > 1;
}

#ifdef MVHR_HAVE_MPI
void check(int rc, const char* what) {
  if (rc == MPI_SUCCESS) return;
  char text[MPI_MAX_ERROR_STRING];
  int n = 0;
  MPI_Error_string(rc, text, &n);
  throw std::runtime_error(std::string("MPI: ") + what + " failed: " + std::string(text, std::size_t(n)));
}

int count_of(std::size_t n, const char* what) {
  if (n > std::size_t(1) << 30) throw std::runtime_error(std::string("MPI: ") + what + ": message too large");
  return int(n);
}
#endif

}  // namespace

bool built_with_mpi() {
#ifdef MVHR_HAVE_MPI
  return true;
#else
  return false;
#endif
}

void init(int& argc, char**& argv) {
  if (g_started || !launched_by_mpi()) return;
#ifdef MVHR_HAVE_MPI
  int provided = 0;
  check(MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided), "MPI_Init_thread");
  g_started = true;
  MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
  check(MPI_Comm_rank(MPI_COMM_WORLD, &g_rank), "MPI_Comm_rank");
  check(MPI_Comm_size(MPI_COMM_WORLD, &g_size), "MPI_Comm_size");
  // A launcher that started N tasks whose MPI does not join them (e.g. srun without a PMI plugin) would give N
  // independent runs of one folder: refused.
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "SLURM_NTASKS"})
    if (const char* e = std::getenv(v); e != nullptr && std::atoi(e) > 1 && std::atoi(e) != g_size) {
      const std::string what = std::string("the launcher started ") + e + " tasks (" + v +
                               ") but MPI joined them into a group of " + std::to_string(g_size) +
                               ": each would train alone. Under Slurm give srun its MPI plugin (srun --mpi=pmix, or "
                               "pmi2), or start the job with mpirun";
      MPI_Finalize();
      g_started = false;
      g_rank = 0, g_size = 1;
      throw std::runtime_error(what);
    }
#else
  (void)argc;
  (void)argv;
  throw std::runtime_error(
      "started by an MPI launcher (mpirun, mpiexec or srun), but this binary was built without MPI: every process "
      "would run alone. Install libopenmpi-dev (scripts/install-deps.sh) and rebuild with -DMVHR_MPI=ON, or run one "
      "process");
#endif
}

void finalize() {
#ifdef MVHR_HAVE_MPI
  if (g_started) MPI_Finalize();
#endif
  g_started = false;
}

int rank() { return g_rank; }
int size() { return g_size; }

std::string rank_label() {
  return g_size > 1 ? "rank " + std::to_string(g_rank) + "/" + std::to_string(g_size) : std::string();
}

void abort(int status) {
#ifdef MVHR_HAVE_MPI
  if (g_started) MPI_Abort(MPI_COMM_WORLD, status);
#endif
  std::exit(status);
}

void barrier() {
#ifdef MVHR_HAVE_MPI
  if (g_size == 1) return;
  // Polled with a pause rather than MPI_Barrier, which spins: the ranks waiting for rank 0 (its evaluation, a
  // checkpoint) leave their cores to it.
  MPI_Request req;
  check(MPI_Ibarrier(MPI_COMM_WORLD, &req), "MPI_Ibarrier");
  for (int done = 0;;) {
    check(MPI_Test(&req, &done, MPI_STATUS_IGNORE), "MPI_Test");
    if (done) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
#endif
}

namespace {
#ifdef MVHR_HAVE_MPI
// Gathered at rank 0 in the element type (floats travel as floats: half the bytes of doubles), added there in
// double in rank order, rounded once to the element type, broadcast.
template <class T>
void sum_gathered_in_rank_order(std::span<T> x, MPI_Datatype type) {
  if (g_size == 1 || x.empty()) return;
  const int n = count_of(x.size(), "sum_in_rank_order");
  thread_local std::vector<T> all;  // kept across calls: a training step reduces its gradients every step
  all.resize(g_rank == 0 ? x.size() * std::size_t(g_size) : 0);
  check(MPI_Gather(x.data(), n, type, all.data(), n, type, 0, MPI_COMM_WORLD), "MPI_Gather");
  if (g_rank == 0)
    for (std::size_t i = 0; i < x.size(); ++i) {
      double s = all[i];
      for (int r = 1; r < g_size; ++r) s += all[std::size_t(r) * x.size() + i];
      x[i] = T(s);
    }
  check(MPI_Bcast(x.data(), n, type, 0, MPI_COMM_WORLD), "MPI_Bcast");
}
#endif
}  // namespace

void sum_in_rank_order(std::span<double> x) {
#ifdef MVHR_HAVE_MPI
  sum_gathered_in_rank_order(x, MPI_DOUBLE);
#else
  (void)x;
#endif
}

void sum_in_rank_order(std::span<float> x) {
#ifdef MVHR_HAVE_MPI
  sum_gathered_in_rank_order(x, MPI_FLOAT);
#else
  (void)x;
#endif
}

double max(double v) {
#ifdef MVHR_HAVE_MPI
  if (g_size > 1) check(MPI_Allreduce(MPI_IN_PLACE, &v, 1, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD), "MPI_Allreduce");
#endif
  return v;
}

std::int64_t sum(std::int64_t v) {
#ifdef MVHR_HAVE_MPI
  long long x = v;
  if (g_size > 1) check(MPI_Allreduce(MPI_IN_PLACE, &x, 1, MPI_LONG_LONG, MPI_SUM, MPI_COMM_WORLD), "MPI_Allreduce");
  return std::int64_t(x);
#else
  return v;
#endif
}

std::string broadcast(const std::string& s) {
#ifdef MVHR_HAVE_MPI
  if (g_size == 1) return s;
  long long n = g_rank == 0 ? (long long)s.size() : 0;
  check(MPI_Bcast(&n, 1, MPI_LONG_LONG, 0, MPI_COMM_WORLD), "MPI_Bcast");
  std::string out = g_rank == 0 ? s : std::string(std::size_t(n), '\0');
  check(MPI_Bcast(out.data(), count_of(std::size_t(n), "broadcast"), MPI_CHAR, 0, MPI_COMM_WORLD), "MPI_Bcast");
  return out;
#else
  return s;
#endif
}

namespace {
std::vector<std::string> gather_impl(const std::string& s, bool all) {
#ifdef MVHR_HAVE_MPI
  if (g_size == 1) return {s};
  int n = count_of(s.size(), "gather");
  std::vector<int> sizes(static_cast<std::size_t>(g_size)), offsets(static_cast<std::size_t>(g_size));
  if (all)
    check(MPI_Allgather(&n, 1, MPI_INT, sizes.data(), 1, MPI_INT, MPI_COMM_WORLD), "MPI_Allgather");
  else
    check(MPI_Gather(&n, 1, MPI_INT, sizes.data(), 1, MPI_INT, 0, MPI_COMM_WORLD), "MPI_Gather");
  std::size_t total = 0;
  for (int r = 0; r < g_size; ++r) {
    if (total > std::size_t(std::numeric_limits<int>::max()))
      throw std::runtime_error("gather: more than 2 GiB in all from " + std::to_string(g_size) +
                               " ranks (MPI counts are int)");
    offsets[std::size_t(r)] = int(total), total += std::size_t(sizes[std::size_t(r)]);
  }
  std::string buf(all || g_rank == 0 ? total : 0, '\0');
  if (all)
    check(MPI_Allgatherv(s.data(), n, MPI_CHAR, buf.data(), sizes.data(), offsets.data(), MPI_CHAR, MPI_COMM_WORLD),
          "MPI_Allgatherv");
  else
    check(MPI_Gatherv(s.data(), n, MPI_CHAR, buf.data(), sizes.data(), offsets.data(), MPI_CHAR, 0, MPI_COMM_WORLD),
          "MPI_Gatherv");
  std::vector<std::string> out;
  if (!all && g_rank != 0) return out;
  for (int r = 0; r < g_size; ++r)
    out.push_back(buf.substr(std::size_t(offsets[std::size_t(r)]), std::size_t(sizes[std::size_t(r)])));
  return out;
#else
  (void)all;
  return {s};
#endif
}
}  // namespace

std::vector<std::string> gather(const std::string& s) { return gather_impl(s, false); }
std::vector<std::string> allgather(const std::string& s) { return gather_impl(s, true); }

}  // namespace mvhr::mpi
