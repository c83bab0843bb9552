// The process group of a data-parallel run: MPI when the binary was built with it (MVHR_MPI) and started by a
// launcher (mpirun, mpiexec, srun); otherwise a group of one, and every call below is a no-op or an identity.
// The collectives are blocking and called by every rank in the same order; none is called from an OpenMP thread.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace mvhr::mpi {

// Built with MPI (the CMake option MVHR_MPI found an MPI library).
bool built_with_mpi();

// Starts MPI when the environment shows a launcher started this process (Open MPI's OMPI_COMM_WORLD_SIZE, PMI or
// PMIx variables, a Slurm step); else nothing. Called once, first thing in main. A launcher's environment in a
// binary built without MPI is an error: std::runtime_error saying so (N copies would each train alone).
void init(int& argc, char**& argv);
// Ends MPI when init started it. Called on every normal exit.
void finalize();

int rank();  // 0 without MPI
int size();  // 1 without MPI
inline bool is_root() { return rank() == 0; }
// "rank r/N" (for messages), "" in a group of one.
std::string rank_label();

// Ends every rank of the job at once with `status` (MPI_Abort), or std::exit(status) in a group of one.
[[noreturn]] void abort(int status);
void barrier();

// x ← Σ over the ranks of x, the same on every rank and the same bits whatever the timing: the buffers are
// gathered at rank 0 and added there in rank order (0, 1, …, N−1) in double precision, then broadcast. MPI's own
// MPI_SUM leaves the order to the algorithm the library picks (by message size, rank count and network), so it
// is not used.
void sum_in_rank_order(std::span<double> x);
void sum_in_rank_order(std::span<float> x);
// The largest of v over the ranks, on every rank.
double max(double v);
std::int64_t sum(std::int64_t v);

// Rank 0's `s`, on every rank.
std::string broadcast(const std::string& s);
// Every rank's `s` in rank order, at rank 0 (other ranks: empty).
std::vector<std::string> gather(const std::string& s);
// Every rank's `s` in rank order, on every rank.
std::vector<std::string> allgather(const std::string& s);

}  // namespace mvhr::mpi
