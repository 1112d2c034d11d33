// CPU clocks, in seconds: the one definition for the run's SPH CPU time (app/run.cpp) and the
// communication timers (comm/exchange.cpp).
#pragma once

#include <time.h>

namespace sph {

// CPU time of the calling thread (CLOCK_THREAD_CPUTIME_ID): an MPI library's own threads and the
// other OpenMP threads do not count.
inline double thread_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// CPU time of the whole process, every thread together (CLOCK_PROCESS_CPUTIME_ID).
inline double process_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

}  // namespace sph
