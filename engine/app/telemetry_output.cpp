#include "app/telemetry_output.hpp"

#include <algorithm>
#include <iomanip>
#include <sstream>

namespace sph {

template <int D>
TelemetryOutput<D>::TelemetryOutput(const io::CaseConfig& cfg, MPI_Comm comm, int threads, OutputErrors& errors)
    : cfg_(cfg), comm_(comm), rank_(comm::rank_of(comm)), ranks_(comm::size_of(comm)), threads_(threads),
      errors_(errors) {}

template <int D>
void TelemetryOutput<D>::open(const std::filesystem::path& out, bool append) {
  file_.open(out / "telemetry.ndjson", std::ios::out | (append ? std::ios::app : std::ios::trunc));
}

template <int D>
void TelemetryOutput<D>::record(const Solver<D>& solver, const comm::Exchange<D>* exchange, const StepTimes& t) {
  const double t0 = comm::wall_seconds();
  step_cpu_.push_back(t.cpu);
  if (solver.steps() % cfg_.telemetry_interval == 0) {
    auto& b = fill_;
    const std::size_t at = b.send.size();
    b.send.resize(at + kRecord);
    double* rec = &b.send[at];
    rec[0] = t.sph;
    rec[1] = t.cpu;
    rec[2] = t.comm;
    rec[3] = t.lb;
    rec[4] = static_cast<double>(solver.fluid_index().size());
    rec[5] = static_cast<double>(solver.ghost_index().size());
    rec[6] = rec[5];
    rec[7] = exchange ? static_cast<double>(exchange->halo_count()) : 0.0;
    if (exchange) {
      const auto box = exchange->decomposition().box(rank_);
      std::copy(box.lo.begin(), box.lo.end(), rec + 8);
      std::copy(box.hi.begin(), box.hi.end(), rec + 8 + D);
    } else {
      for (int a = 0; a < D; ++a) {
        rec[8 + a] = solver.lattice_lo(a);
        rec[8 + D + a] = solver.lattice_hi(a);
      }
    }
    rec[8 + 2 * D] = threads_;
    if (rank_ == 0) b.meta.insert(b.meta.end(), {static_cast<double>(solver.steps()), solver.time(), t.dt, t.wall});
    if (b.send.size() == static_cast<std::size_t>(kBatch * kRecord)) flush(false);
  }
  seconds_ += comm::wall_seconds() - t0;
}

template <int D>
void TelemetryOutput<D>::write(Batch& b) {
  b.gather.wait();
  if (rank_ != 0 || b.meta.empty()) return;
  const std::size_t n = b.meta.size() / 4;
  std::ostringstream o;
  o << std::setprecision(9);
  for (std::size_t k = 0; k < n; ++k) {
    const double* m = &b.meta[4 * k];
    o << "{\"step\":" << static_cast<long long>(m[0]) << ",\"t\":" << m[1] << ",\"dt\":" << m[2]
      << ",\"wall_time\":" << m[3] << ",\"ranks\":[";
    for (int r = 0; r < ranks_; ++r) {
      const double* v = &b.recv[(static_cast<std::size_t>(r) * n + k) * kRecord];
      o << (r ? "," : "") << "{\"rank\":" << r << ",\"sph_time\":" << v[0] << ",\"sph_cpu\":" << v[1]
        << ",\"comm_time\":" << v[2] << ",\"lb_time\":" << v[3] << ",\"n_fluid\":" << static_cast<long>(v[4])
        << ",\"n_wall\":" << static_cast<long>(v[5]) << ",\"n_interp\":" << static_cast<long>(v[6])
        << ",\"n_halo\":" << static_cast<long>(v[7]) << ",\"bounds\":{\"min\":[";
      for (int a = 0; a < D; ++a) o << (a ? "," : "") << v[8 + a];
      o << "],\"max\":[";
      for (int a = 0; a < D; ++a) o << (a ? "," : "") << v[8 + D + a];
      o << "]},\"threads\":" << static_cast<long>(v[8 + 2 * D]) << "}";
    }
    o << "]}\n";
  }
  file_ << o.str();
  file_.flush();  // whole lines only: the service reads the file while the run goes on
  errors_.note_stream(file_, "telemetry.ndjson");
}

template <int D>
void TelemetryOutput<D>::flush(bool final) {
  write(flight_);
  flight_ = std::move(fill_);
  fill_ = Batch{};
  auto& b = flight_;
  if (rank_ == 0) b.recv.resize(b.send.size() * static_cast<std::size_t>(ranks_));
  b.gather = comm::PendingGather(comm_, b.send, b.recv);
  if (final) write(flight_);
}

template <int D>
void TelemetryOutput<D>::drain() {
  flush(true);
  flight_ = Batch{};
}

template <int D>
double TelemetryOutput<D>::critical_path() {
  std::vector<double> worst(step_cpu_.size());
  comm::max_to_root(comm_, step_cpu_, worst);
  double sum = 0;
  for (const double w : worst) sum += w;
  return sum;
}

template class TelemetryOutput<2>;
template class TelemetryOutput<3>;

}  // namespace sph
