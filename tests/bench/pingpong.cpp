// Benchmark (not a test): MPI ping-pong between ranks 0 and 1, the latency and bandwidth that
// the performance model (tests/bench/perf_model.py) charges each halo message.
//   mpicxx -O2 -std=c++20 tests/bench/pingpong.cpp -o pingpong
//   mpirun -np 2 ./pingpong [--json FILE] [--reps N]
// For each message size (8 B to 8 MiB, powers of 4) rank 0
// sends, rank 1 sends back: one-way time = round trip / 2, the median of `reps` round trips
// after a warm-up. Latency is the one-way time of an 8-byte message; bandwidth the slope of a
// least-squares fit t(b) = alpha + b / beta over the messages of 64 KiB and more.
// Other ranks, if any, only wait (so it also measures the pair under oversubscription).
#include <mpi.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Median one-way time (s) of `bytes`-byte messages between ranks 0 and 1.
double one_way(int rank, std::size_t bytes, int reps, std::vector<char>& buf) {
  constexpr int tag = 7;
  std::vector<double> rtt;
  rtt.reserve(static_cast<std::size_t>(reps));
  const int count = static_cast<int>(bytes);
  for (int r = -reps / 10 - 2; r < reps; ++r) {  // the first round trips warm up and are dropped
    MPI_Barrier(MPI_COMM_WORLD);
    const double t0 = MPI_Wtime();
    if (rank == 0) {
      MPI_Send(buf.data(), count, MPI_BYTE, 1, tag, MPI_COMM_WORLD);
      MPI_Recv(buf.data(), count, MPI_BYTE, 1, tag, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
    } else if (rank == 1) {
      MPI_Recv(buf.data(), count, MPI_BYTE, 0, tag, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
      MPI_Send(buf.data(), count, MPI_BYTE, 0, tag, MPI_COMM_WORLD);
    }
    if (r >= 0) rtt.push_back(MPI_Wtime() - t0);
  }
  return median(rtt) / 2;
}

// Median time (s) of one MPI_Allreduce of `n` doubles (MPI_MAX) over every rank.
double allreduce_time(int n, int reps) {
  std::vector<double> v(static_cast<std::size_t>(n), 1.0);
  std::vector<double> t;
  for (int r = -reps / 10 - 2; r < reps; ++r) {
    MPI_Barrier(MPI_COMM_WORLD);
    const double t0 = MPI_Wtime();
    MPI_Allreduce(MPI_IN_PLACE, v.data(), n, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD);
    const double dt = MPI_Wtime() - t0;
    double worst = 0;
    MPI_Allreduce(&dt, &worst, 1, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD);
    if (r >= 0) t.push_back(worst);
  }
  return median(t);
}

}  // namespace

int main(int argc, char** argv) {
  MPI_Init(&argc, &argv);
  int rank = 0, size = 1;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  std::string json;
  int reps = 200;
  for (int a = 1; a < argc; ++a) {
    if (!std::strcmp(argv[a], "--json") && a + 1 < argc) json = argv[++a];
    else if (!std::strcmp(argv[a], "--reps") && a + 1 < argc) reps = std::max(10, std::atoi(argv[++a]));
  }
  if (size < 2) {
    if (rank == 0) std::fprintf(stderr, "pingpong: needs at least 2 ranks\n");
    MPI_Finalize();
    return 2;
  }
  std::vector<std::size_t> sizes;
  for (std::size_t b = 8; b <= (std::size_t{8} << 20); b *= 4) sizes.push_back(b);
  std::vector<char> buf(sizes.back(), 1);
  std::vector<double> t(sizes.size());
  for (std::size_t k = 0; k < sizes.size(); ++k) {
    // fewer repetitions for the big messages (each is milliseconds)
    const int r = sizes[k] >= (std::size_t{1} << 20) ? std::max(10, reps / 10) : reps;
    t[k] = one_way(rank, sizes[k], r, buf);
  }
  const double ar = allreduce_time(2, reps);
  if (rank == 0) {
    // Least squares t = alpha + b / beta over the large messages.
    double sb = 0, st = 0, sbb = 0, sbt = 0;
    int n = 0;
    for (std::size_t k = 0; k < sizes.size(); ++k) {
      if (sizes[k] < (std::size_t{64} << 10)) continue;
      const double b = static_cast<double>(sizes[k]);
      sb += b;
      st += t[k];
      sbb += b * b;
      sbt += b * t[k];
      ++n;
    }
    const double slope = (n * sbt - sb * st) / (n * sbb - sb * sb);
    const double latency = t[0];
    const double bandwidth = 1.0 / slope;
    std::printf("MPI ping-pong, %d ranks (ranks 0 and 1 exchange), one-way median times:\n", size);
    for (std::size_t k = 0; k < sizes.size(); ++k)
      std::printf("  %10zu B  %10.2f us  %8.3f GB/s\n", sizes[k], t[k] * 1e6,
                  static_cast<double>(sizes[k]) / t[k] / 1e9);
    std::printf("latency (8 B one way) %.2f us; bandwidth (fit over >= 64 KiB) %.2f GB/s; "
                "MPI_Allreduce of 2 doubles over %d ranks %.2f us\n",
                latency * 1e6, bandwidth / 1e9, size, ar * 1e6);
    if (!json.empty()) {
      FILE* f = std::fopen(json.c_str(), "w");
      if (!f) {
        std::fprintf(stderr, "pingpong: cannot write %s\n", json.c_str());
        MPI_Abort(MPI_COMM_WORLD, 4);
      }
      std::fprintf(f, "{\"ranks\": %d, \"latency_s\": %.9g, \"bandwidth_Bps\": %.9g, \"allreduce_s\": %.9g, \"sizes\": [",
                   size, latency, bandwidth, ar);
      for (std::size_t k = 0; k < sizes.size(); ++k)
        std::fprintf(f, "%s{\"bytes\": %zu, \"one_way_s\": %.9g}", k ? ", " : "", sizes[k], t[k]);
      std::fprintf(f, "]}\n");
      std::fclose(f);
    }
  }
  MPI_Finalize();
  return 0;
}
