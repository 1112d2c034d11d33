#include "app/gauge_output.hpp"

#include <iomanip>

#include "app/gauges.hpp"
#include "comm/collectives.hpp"

namespace sph {

namespace {

// Combine gauge partials of all ranks: counts add, maxima take the max, ExactSums add exactly,
// so the result does not depend on the decomposition.
void reduce_partials(GaugePartials& gp, MPI_Comm comm) {
  for (auto& h : gp.hist) {
    comm::all_sum(comm, h.count);
    comm::all_max(comm, h.max_coord);
  }
  for (auto* sums : {&gp.num, &gp.den, &gp.solid_f, &gp.solid_torque}) comm::all_sum_exact(comm, *sums);
}

}  // namespace

template <int D>
GaugeOutput<D>::GaugeOutput(const io::CaseConfig& cfg, MPI_Comm comm, OutputErrors& errors)
    : cfg_(cfg), comm_(comm), rank_(comm::rank_of(comm)), ranks_(comm::size_of(comm)), errors_(errors) {}

template <int D>
void GaugeOutput<D>::open(const std::filesystem::path& out, bool append) {
  file_.open(out / "gauges.csv", std::ios::out | (append ? std::ios::app : std::ios::trunc));
  file_ << std::setprecision(9);
  if (append) return;
  file_ << "t";
  for (const auto& g : cfg_.gauges) file_ << ',' << g.name;
  for (const auto& name : solid_gauge_names(cfg_.solids, D)) file_ << ',' << name;
  file_ << '\n';
}

template <int D>
void GaugeOutput<D>::write(const Solver<D>& solver) {
  GaugePartials gp = gauge_partials(solver, cfg_.gauges);
  if (ranks_ > 1) reduce_partials(gp, comm_);
  if (rank_ != 0) return;
  const auto v = gauge_values(gp, cfg_.gauges, solver.params().dx);
  file_ << solver.time();
  for (const double x : v) file_ << ',' << x;
  for (const double x : solid_gauge_values(gp, solver)) file_ << ',' << x;
  file_ << '\n';
  file_.flush();
  errors_.note_stream(file_, "gauges.csv");
}

template <int D>
void GaugeOutput<D>::flush() {
  file_.flush();
  errors_.note_stream(file_, "gauges.csv");
}

template class GaugeOutput<2>;
template class GaugeOutput<3>;

}  // namespace sph
