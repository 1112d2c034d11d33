#include "app/telemetry_output.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cstring>
#include <string>
#include <string_view>
#include <type_traits>

namespace sph {

template <int D>
TelemetryOutput<D>::TelemetryOutput(const io::CaseConfig& cfg, MPI_Comm comm, int threads, OutputErrors& errors)
    : cfg_(cfg), comm_(comm), rank_(comm::rank_of(comm)), ranks_(comm::size_of(comm)), threads_(threads),
      errors_(errors) {}

template <int D>
void TelemetryOutput<D>::open(const std::filesystem::path& out, bool append) {
  file_.open(out / "telemetry.ndjson", std::ios::out | (append ? std::ios::app : std::ios::trunc));
}

namespace {

// Text into a fixed buffer: numbers as printf's %.9g writes them (std::to_chars, general, 9
// digits: what an ostream with setprecision(9) writes, with no locale and no allocation).
struct TextOut {
  char* p;
  char* end;
  void text(std::string_view s) {
    const std::size_t n = std::min(s.size(), static_cast<std::size_t>(end - p));
    std::memcpy(p, s.data(), n);
    p += n;
  }
  void value(double v) { p = std::to_chars(p, end, v, std::chars_format::general, 9).ptr; }
  void value(long long v) { p = std::to_chars(p, end, v).ptr; }
  // `lead` (the separator and the key), then the value
  template <class T>
  void field(std::string_view lead, T v) {
    text(lead);
    if constexpr (std::is_floating_point_v<T>) value(static_cast<double>(v));
    else value(static_cast<long long>(v));
  }
  template <std::size_t N>
  void array(std::string_view lead, const std::array<double, N>& v) {
    text(lead);
    for (std::size_t a = 0; a < N; ++a) {
      if (a) text(",");
      value(v[a]);
    }
    text("]");
  }
};

}  // namespace

template <int D>
void write_rank_record(const RankRecord<D>& r, char* slot) {
  std::memset(slot, 0, rank_record_slot<D>);
  TextOut o{slot, slot + rank_record_slot<D> - 1};  // the last byte stays NUL
  o.field("{\"rank\":", r.rank);
  o.field(",\"sph_time\":", r.sph);
  o.field(",\"sph_cpu\":", r.cpu);
  o.field(",\"comm_time\":", r.comm);
  o.field(",\"lb_time\":", r.lb);
  o.field(",\"n_fluid\":", r.n_fluid);
  o.field(",\"n_wall\":", r.n_wall);
  o.field(",\"n_interp\":", r.n_interp);
  o.field(",\"n_halo\":", r.n_halo);
  o.array(",\"bounds\":{\"min\":[", r.lo);
  o.array(",\"max\":[", r.hi);
  o.field("},\"threads\":", r.threads);
  o.text("}");
}

template <int D>
void TelemetryOutput<D>::record(const Solver<D>& solver, const comm::Exchange<D>* exchange, const StepTimes& t) {
  const double t0 = comm::wall_seconds();
  step_cpu_.push_back(t.cpu);
  if (solver.steps() % cfg_.telemetry_interval == 0) {
    // This rank's record as the text of its entry in the line's "ranks", written here, so that
    // rank 0 only joins P texts per line instead of formatting P records (at 1,920 ranks that
    // was 2.4 ms of every step on rank 0, which every other rank then waited for).
    RankRecord<D> r;
    r.rank = rank_;
    r.sph = t.sph;
    r.cpu = t.cpu;
    r.comm = t.comm;
    r.lb = t.lb;
    r.n_fluid = static_cast<long>(solver.fluid_index().size());
    r.n_wall = r.n_interp = static_cast<long>(solver.ghost_index().size());
    r.n_halo = exchange ? static_cast<long>(exchange->halo_count()) : 0;
    if (exchange) {
      const auto box = exchange->decomposition().box(rank_);
      std::copy(box.lo.begin(), box.lo.end(), r.lo.begin());
      std::copy(box.hi.begin(), box.hi.end(), r.hi.begin());
    } else {
      for (int a = 0; a < D; ++a) {
        r.lo[a] = solver.lattice_lo(a);
        r.hi[a] = solver.lattice_hi(a);
      }
    }
    r.threads = threads_;
    auto& b = fill_;
    const std::size_t at = b.send.size();
    b.send.resize(at + kSlot);
    write_rank_record(r, &b.send[at]);
    if (rank_ == 0) b.meta.insert(b.meta.end(), {static_cast<double>(solver.steps()), solver.time(), t.dt, t.wall});
    if (b.send.size() == kBatch * kSlot) flush(false);
  }
  seconds_ += comm::wall_seconds() - t0;
}

template <int D>
void TelemetryOutput<D>::write(Batch& b) {
  b.gather.wait();
  if (rank_ != 0 || b.meta.empty()) return;
  const std::size_t n = b.meta.size() / 4;
  std::string out;
  out.reserve(n * (96 + static_cast<std::size_t>(ranks_) * (kSlot / 2)));
  for (std::size_t k = 0; k < n; ++k) {
    const double* m = &b.meta[4 * k];
    char head[128];  // at most 111 characters
    TextOut o{head, head + sizeof head};
    o.field("{\"step\":", static_cast<long long>(m[0]));
    o.field(",\"t\":", m[1]);
    o.field(",\"dt\":", m[2]);
    o.field(",\"wall_time\":", m[3]);
    o.text(",\"ranks\":[");
    out.append(head, o.p);
    for (int r = 0; r < ranks_; ++r) {
      const char* v = &b.recv[(static_cast<std::size_t>(r) * n + k) * kSlot];
      if (r) out += ',';
      out.append(v, ::strnlen(v, kSlot));
    }
    out += "]}\n";
  }
  file_ << out;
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

template void write_rank_record<2>(const RankRecord<2>&, char*);
template void write_rank_record<3>(const RankRecord<3>&, char*);
template class TelemetryOutput<2>;
template class TelemetryOutput<3>;

}  // namespace sph
