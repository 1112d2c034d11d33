#include "app/snapshot_output.hpp"

#include <iomanip>
#include <sstream>

#include "comm/collectives.hpp"
#include "io/disk.hpp"

namespace sph {

namespace {

std::string snapshot_name(int index) {
  std::ostringstream s;
  s << "particles_" << std::setw(5) << std::setfill('0') << index << ".h5";
  return s.str();
}

}  // namespace

template <int D>
SnapshotOutput<D>::SnapshotOutput(MPI_Comm comm, std::filesystem::path out, OutputErrors& errors,
                                  std::function<void()> agree)
    : comm_(comm), rank_(comm::rank_of(comm)), out_(std::move(out)), errors_(errors), agree_(std::move(agree)) {}

template <int D>
void SnapshotOutput<D>::open(const io::json* restart_entries) {
  std::vector<std::pair<std::string, int>> fields = {{"position", D}, {"velocity", D}, {"density", 1}, {"pressure", 1}};
  xdmf_.emplace(out_ / "particles.xdmf", D, fields);
  if (restart_entries)
    for (const io::json& e : *restart_entries)
      if (std::filesystem::exists(out_ / e.at(0).get<std::string>()))
        add_entry({e.at(0).get<std::string>(), e.at(1).get<double>(), e.at(2).get<std::uint64_t>()});
}

template <int D>
void SnapshotOutput<D>::restore(int written, double last_time) {
  written_ = written;
  last_time_ = last_time;
}

template <int D>
void SnapshotOutput<D>::write(const Solver<D>& solver) {
  // Local rows: every fluid particle this rank holds (lost ones too), at row = global id.
  const std::size_t n = solver.size();
  std::vector<std::uint64_t> ids;
  std::vector<double> pos, vel, rho, pres;
  ids.reserve(solver.n_fluid());
  for (std::size_t i = 0; i < n; ++i) {
    if (solver.is_ghost(i) || !solver.owned(i)) continue;
    ids.push_back(solver.gid(i));
    for (int a = 0; a < D; ++a) pos.push_back(solver.x()[a][i]);
    for (int a = 0; a < D; ++a) vel.push_back(solver.u()[a][i]);
    rho.push_back(solver.rho()[i]);
    pres.push_back(solver.pressure()[i]);
  }
  io::SnapshotHeader h{solver.time(), solver.steps(), D, solver.n_fluid()};
  const std::string name = snapshot_name(written_);
  // Free space for the whole file, decided by all ranks before the collective write: a parallel
  // HDF5 write that runs out of space can leave the ranks waiting in H5Fclose.
  if (rank_ == 0 && !errors_.any()) errors_.note(io::check_free_space(out_, io::snapshot_bytes(solver.n_fluid(), D), name));
  agree_();
  try {
    io::write_snapshot(out_ / name, comm_, h, ids,
                       {{"position", D, pos}, {"velocity", D, vel}, {"density", 1, rho}, {"pressure", 1, pres}});
  } catch (const std::runtime_error& e) {  // thrown on every rank together (write_snapshot agrees)
    errors_.note(e.what());
    agree_();
  }
  if (rank_ == 0) try {
      add_entry({name, solver.time(), solver.n_fluid()});
    } catch (const std::exception& e) {
      errors_.note(e.what());
    }
  ++written_;
  last_time_ = solver.time();
}

template <int D>
io::json SnapshotOutput<D>::index_json() const {
  io::json xd = io::json::array();
  for (const auto& e : entries_) xd.push_back({e.h5_name, e.time, e.n_global});
  return xd;
}

template <int D>
void SnapshotOutput<D>::add_entry(const io::XdmfSeries::Entry& e) {
  xdmf_->add(e);
  entries_.push_back(e);
}

template class SnapshotOutput<2>;
template class SnapshotOutput<3>;

}  // namespace sph
