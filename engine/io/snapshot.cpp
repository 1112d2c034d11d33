// Parallel HDF5 snapshots (collective MPI-IO) and the XDMF series that indexes them for
// ParaView. Contract in snapshot.hpp. When the ranks' rows are scattered over the id range (a
// spatial decomposition of particles numbered on a lattice, or mixed by the flow), they are first
// exchanged into one contiguous block of ids per rank, so that every rank writes one hyperslab:
// HDF5 flattens a selection of many runs into an MPI datatype per dataset, which at 10^5-10^6
// runs costs more than the write itself (tests/bench/snapshot_write.sh).
#include "io/snapshot.hpp"
#include "io/files.hpp"  // write_file_durable: the index
#include "io/text.hpp"   // exact_double: the index's times

#include "comm/agree.hpp"  // header only: the one error->all agreement

#include <hdf5.h>

#include <algorithm>
#include <array>
#include <bit>
#include <charconv>
#include <climits>
#include <cstring>
#include <fstream>
#include <map>
#include <new>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <utility>

namespace sph::io {
namespace {

namespace fs = std::filesystem;

// ---------------------------------------------------------------------------------------------
// HDF5 plumbing

// Owns one HDF5 identifier and closes it with the matching H5?close.
class H5Id {
 public:
  using Closer = herr_t (*)(hid_t);
  H5Id(hid_t id, Closer closer) : id_(id), closer_(closer) {}
  H5Id(const H5Id&) = delete;
  H5Id& operator=(const H5Id&) = delete;
  ~H5Id() { close(); }

  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  void reset(hid_t id) {
    close();
    id_ = id;
  }
  // Gives up ownership without closing.
  void release() { id_ = H5I_INVALID_HID; }
  // Closes now; false if HDF5 reported an error (H5Fclose flushes, so its result matters).
  bool close() {
    if (id_ < 0) return true;
    const herr_t rc = closer_(id_);
    id_ = H5I_INVALID_HID;
    return rc >= 0;
  }

 private:
  hid_t id_;
  Closer closer_;
};

// HDF5 prints its error stack to stderr by default; we report errors as exceptions instead.
class QuietHdf5Errors {
 public:
  QuietHdf5Errors() {
    H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  QuietHdf5Errors(const QuietHdf5Errors&) = delete;
  QuietHdf5Errors& operator=(const QuietHdf5Errors&) = delete;
  ~QuietHdf5Errors() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

herr_t collect_error_frame(unsigned n, const H5E_error2_t* frame, void* out) {
  // The innermost frames say what failed and why (e.g. "unable to open file ... errno = 2").
  constexpr unsigned kFrames = 3;
  if (n >= kFrames) return 0;
  auto& text = *static_cast<std::string*>(out);
  char minor[160] = {};
  H5Eget_msg(frame->min_num, nullptr, minor, sizeof minor);
  if (!text.empty()) text += "; ";
  text += frame->func_name ? frame->func_name : "?";
  text += ": ";
  text += frame->desc ? frame->desc : "";
  if (minor[0] != '\0') {
    text += " (";
    text += minor;
    text += ")";
  }
  return 0;
}

// `what` plus the current HDF5 error stack, innermost frame first; clears the stack.
std::string hdf5_error(const std::string& what) {
  std::string stack;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, collect_error_frame, &stack);
  H5Eclear2(H5E_DEFAULT);
  return stack.empty() ? what : what + ": " + stack;
}

// ---------------------------------------------------------------------------------------------
// Collective error handling: LAMMPS' error->all. Every rank learns whether any rank failed and
// gets the lowest failing rank's message, so all ranks throw the same error at the same point and
// none is left waiting in a collective call.

std::string snapshot_message(const fs::path& file, const std::string& message) {
  return "write_snapshot " + file.string() + ": " + message;
}

void agree(MPI_Comm comm, const fs::path& file, const std::string& local_error) {
  const std::string message = comm::agree_on_error(comm, local_error);
  if (!message.empty()) throw std::runtime_error(snapshot_message(file, message));
}

// ---------------------------------------------------------------------------------------------
// Input validation

// FNV-1a, to compare the call's arguments across ranks with one reduction.
struct Fnv1a {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  void bytes(const void* p, std::size_t n) {
    const auto* b = static_cast<const unsigned char*>(p);
    for (std::size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 0x100000001b3ULL;
  }
  template <class T>
  void value(const T& v) {
    bytes(&v, sizeof v);
  }
  void text(const std::string& s) {
    value(s.size());
    bytes(s.data(), s.size());
  }
};

// splitmix64 finaliser: a bijection on 64-bit words with good avalanche.
std::uint64_t mix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// Local rows in ascending id order: order[k] is the local row holding the k-th smallest id.
// `identity` when the caller's rows were already sorted (then order is left empty).
struct SortedRows {
  std::vector<std::uint64_t> ids;
  std::vector<std::size_t> order;
  bool identity = true;
  std::uint64_t id(std::size_t k, std::span<const std::uint64_t> given) const {
    return identity ? given[k] : ids[k];
  }
};

SortedRows sort_rows(std::span<const std::uint64_t> ids) {
  SortedRows rows;
  if (std::is_sorted(ids.begin(), ids.end())) return rows;
  rows.identity = false;
  std::vector<std::pair<std::uint64_t, std::size_t>> keyed(ids.size());
  for (std::size_t r = 0; r < ids.size(); ++r) keyed[r] = {ids[r], r};
  std::sort(keyed.begin(), keyed.end());
  rows.ids.resize(ids.size());
  rows.order.resize(ids.size());
  for (std::size_t k = 0; k < keyed.size(); ++k) {
    rows.ids[k] = keyed[k].first;
    rows.order[k] = keyed[k].second;
  }
  return rows;
}

// Checks that need no communication; empty string when the rank's input is fine.
std::string check_local(const SnapshotHeader& header, std::span<const std::uint64_t> ids,
                        const SortedRows& rows, const std::vector<SnapshotField>& fields) {
  if (header.dimension != 2 && header.dimension != 3)
    return "dimension must be 2 or 3, got " + std::to_string(header.dimension);
  std::set<std::string> names;
  for (const SnapshotField& f : fields) {
    if (f.name.empty() || f.name.find('/') != std::string::npos || f.name == "." || f.name == "id")
      return "field name '" + f.name + "' is not allowed (empty, contains '/', or reserved \"id\")";
    if (!names.insert(f.name).second) return "field '" + f.name + "' given twice";
    if (f.components < 1)
      return "field '" + f.name + "' has " + std::to_string(f.components) + " components";
    const std::size_t expected = ids.size() * static_cast<std::size_t>(f.components);
    if (f.data.size() != expected)
      return "field '" + f.name + "' holds " + std::to_string(f.data.size()) +
             " values, expected " + std::to_string(ids.size()) + " rows x " +
             std::to_string(f.components) + " components";
  }
  for (std::size_t k = 0; k < ids.size(); ++k) {
    const std::uint64_t id = rows.id(k, ids);
    if (id >= header.n_global)
      return "id " + std::to_string(id) + " out of range [0, " + std::to_string(header.n_global) +
             ")";
    if (k > 0 && id == rows.id(k - 1, ids)) return "id " + std::to_string(id) + " given twice";
  }
  return {};
}

// Checks across ranks: every rank called with the same path, header and field list, and the
// ids of all ranks are exactly [0, n_global). The id set is compared through its count and a sum
// of mixed ids (mod 2^64) against the same sum over [0, n_global), each rank summing a 1/size
// share of the range: exact for a count mismatch, and a duplicate-plus-gap goes unnoticed only if
// two 64-bit mixes collide. Every row being written matters: a row nobody writes would be
// whatever the disk held (no fill value is written), breaking reproducibility.
//
// Returns how many ranks hold rows that are not one contiguous run of ids (`scattered` here), which
// rides on the same reduction.
int check_global(MPI_Comm comm, const fs::path& file, const SnapshotHeader& header,
                 std::span<const std::uint64_t> ids, const std::vector<SnapshotField>& fields,
                 bool scattered) {
  int rank = 0;
  int size = 1;
  MPI_Comm_rank(comm, &rank);
  MPI_Comm_size(comm, &size);

  Fnv1a spec;
  spec.text(file.string());
  spec.value(header.n_global);
  spec.value(header.dimension);
  spec.value(header.step);
  spec.value(std::bit_cast<std::uint64_t>(header.time));
  spec.value(fields.size());
  for (const SnapshotField& f : fields) {
    spec.text(f.name);
    spec.value(f.components);
  }
  // max(h) and max(~h) = ~min(h): equal on all ranks iff h is.
  std::array<std::uint64_t, 2> spec_local{spec.h, ~spec.h};
  std::array<std::uint64_t, 2> spec_max{};
  MPI_Allreduce(spec_local.data(), spec_max.data(), 2, MPI_UINT64_T, MPI_MAX, comm);
  if (spec_max[0] != ~spec_max[1])
    throw std::runtime_error(snapshot_message(
        file, "ranks disagree on the path, header (time, step, dimension, n_global) or fields"));

  const std::uint64_t n = header.n_global;
  const std::uint64_t share = n / static_cast<std::uint64_t>(size);
  const std::uint64_t share_begin = share * static_cast<std::uint64_t>(rank);
  const std::uint64_t share_end = rank + 1 == size ? n : share_begin + share;
  std::uint64_t mixed = 0;  // wraps mod 2^64 by design
  for (const std::uint64_t id : ids) mixed += mix(id);
  for (std::uint64_t i = share_begin; i < share_end; ++i) mixed -= mix(i);
  std::array<std::uint64_t, 3> local{static_cast<std::uint64_t>(ids.size()), mixed,
                                     scattered ? 1U : 0U};
  std::array<std::uint64_t, 3> total{};
  MPI_Allreduce(local.data(), total.data(), 3, MPI_UINT64_T, MPI_SUM, comm);
  if (total[0] != n)
    throw std::runtime_error(snapshot_message(
        file, "ranks hold " + std::to_string(total[0]) + " rows in total but n_global is " +
                  std::to_string(n) + " (ids missing or duplicated across ranks)"));
  if (total[1] != 0)
    throw std::runtime_error(snapshot_message(
        file,
        "ids are duplicated across ranks (the row count matches n_global, so some id in [0, " +
            std::to_string(n) + ") is missing)"));
  return static_cast<int>(total[2]);
}

// ---------------------------------------------------------------------------------------------
// Writing

struct Run {
  hsize_t start;
  hsize_t length;
};

std::vector<Run> id_runs(std::span<const std::uint64_t> ids, const SortedRows& rows) {
  std::vector<Run> runs;
  for (std::size_t k = 0; k < ids.size(); ++k) {
    const auto id = static_cast<hsize_t>(rows.id(k, ids));
    if (!runs.empty() && runs.back().start + runs.back().length == id)
      ++runs.back().length;
    else
      runs.push_back({id, 1});
  }
  return runs;
}

// A fresh dataspace of `dims` with `runs` selected as hyperslab blocks of full rows.
// H5S_SELECT_OR merges into the whole selection built so far, so a long sequence of ORs costs
// O(runs^2) (HDF5 1.10: 0.7 s for 6,700 runs); halves are therefore built separately and merged
// with H5Scombine_select, which keeps the total near O(runs log runs).
hid_t select_runs(const hsize_t* dims, int rank, std::span<const Run> runs) {
  constexpr std::size_t kLeafRuns = 8;
  if (runs.size() > kLeafRuns) {
    const std::size_t half = runs.size() / 2;
    H5Id low(select_runs(dims, rank, runs.first(half)), H5Sclose);
    H5Id high(select_runs(dims, rank, runs.subspan(half)), H5Sclose);
    if (!low.valid() || !high.valid()) return H5I_INVALID_HID;
    return H5Scombine_select(low.get(), H5S_SELECT_OR, high.get());
  }
  H5Id space(H5Screate_simple(rank, dims, nullptr), H5Sclose);
  const hsize_t one[2] = {1, 1};
  H5S_seloper_t op = H5S_SELECT_SET;
  for (const Run& run : runs) {
    const hsize_t start[2] = {run.start, 0};
    const hsize_t block[2] = {run.length, dims[1]};
    if (!space.valid() || H5Sselect_hyperslab(space.get(), op, start, nullptr, one, block) < 0)
      return H5I_INVALID_HID;
    op = H5S_SELECT_OR;
  }
  const hid_t id = space.get();
  space.release();
  return id;
}

// The file dataspace of a (n_global) or (n_global, components) dataset with this rank's rows
// selected, in ascending row order (the order of the packed buffer); nothing for a rank without
// rows.
hid_t row_selection(std::uint64_t n_global, int components, const std::vector<Run>& runs) {
  const int rank = components == 1 ? 1 : 2;
  const hsize_t dims[2] = {static_cast<hsize_t>(n_global), static_cast<hsize_t>(components)};
  if (!runs.empty()) return select_runs(dims, rank, runs);
  H5Id space(H5Screate_simple(rank, dims, nullptr), H5Sclose);
  if (!space.valid() || H5Sselect_none(space.get()) < 0) return H5I_INVALID_HID;
  const hid_t id = space.get();
  space.release();
  return id;
}

class SnapshotFile {
 public:
  SnapshotFile(MPI_Comm comm, const fs::path& final_path, const fs::path& tmp_path,
               const SnapshotHeader& header, std::vector<Run> runs)
      : comm_(comm),
        final_path_(final_path),
        header_(header),
        runs_(std::move(runs)),
        fapl_(H5Pcreate(H5P_FILE_ACCESS), H5Pclose),
        fcpl_(H5Pcreate(H5P_FILE_CREATE), H5Pclose),
        dcpl_(H5Pcreate(H5P_DATASET_CREATE), H5Pclose),
        dxpl_(H5Pcreate(H5P_DATASET_XFER), H5Pclose),
        file_(H5I_INVALID_HID, H5Fclose) {
    std::string error;
    if (!fapl_.valid() || !fcpl_.valid() || !dcpl_.valid() || !dxpl_.valid() ||
        H5Pset_fapl_mpio(fapl_.get(), comm, MPI_INFO_NULL) < 0 ||
        // Metadata reads and writes as collective operations: no per-rank metadata storms.
        H5Pset_all_coll_metadata_ops(fapl_.get(), true) < 0 ||
        H5Pset_coll_metadata_write(fapl_.get(), true) < 0 ||
        // No creation/modification times in object headers: same data, same bytes.
        H5Pset_obj_track_times(fcpl_.get(), false) < 0 ||
        H5Pset_obj_track_times(dcpl_.get(), false) < 0 ||
        // Every row is written, so no fill pass (the coverage check guarantees it).
        H5Pset_fill_time(dcpl_.get(), H5D_FILL_TIME_NEVER) < 0 ||
        H5Pset_dxpl_mpio(dxpl_.get(), H5FD_MPIO_COLLECTIVE) < 0)
      error = hdf5_error("setting up HDF5 property lists");
    agree(comm_, final_path_, error);

    file_.reset(H5Fcreate(tmp_path.c_str(), H5F_ACC_TRUNC, fcpl_.get(), fapl_.get()));
    agree(comm_, final_path_,
          file_.valid() ? "" : hdf5_error("cannot create " + tmp_path.string()));
  }

  void attribute(const char* name, hid_t file_type, hid_t mem_type, const void* value) {
    std::string error;
    H5Id space(H5Screate(H5S_SCALAR), H5Sclose);
    H5Id attr(space.valid()
                  ? H5Acreate2(file_.get(), name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT)
                  : H5I_INVALID_HID,
              H5Aclose);
    if (!attr.valid() || H5Awrite(attr.get(), mem_type, value) < 0)
      error = hdf5_error(std::string("writing attribute ") + name);
    agree(comm_, final_path_, error);
  }

  // Creates dataset `name` of shape (n_global[, components]) and writes this rank's rows:
  // `values` holds them packed in ascending id order, `components` values per row.
  void dataset(const std::string& name, int components, hid_t file_type, hid_t mem_type,
               const void* values, std::size_t n_rows) {
    const hid_t file_space = selection(components);
    H5Id dset(H5Dcreate2(file_.get(), name.c_str(), file_type, file_space, H5P_DEFAULT, dcpl_.get(),
                         H5P_DEFAULT),
              H5Dclose);
    std::string error = dset.valid() ? "" : hdf5_error("creating dataset " + name);

    // Memory: the packed rows as one contiguous run; a rank without rows selects nothing.
    const hsize_t n_values = std::max<hsize_t>(1, n_rows * static_cast<hsize_t>(components));
    H5Id mem_space(H5Screate_simple(1, &n_values, nullptr), H5Sclose);
    if (error.empty() && !mem_space.valid()) error = hdf5_error("H5Screate_simple");
    if (error.empty() && n_rows == 0 && H5Sselect_none(mem_space.get()) < 0)
      error = hdf5_error("H5Sselect_none");
    agree(comm_, final_path_, error);  // before the collective write, which all ranks must enter

    // A zero-row dataset has no storage address; HDF5 refuses even an empty write to it.
    // n_global is the same everywhere, so all ranks skip the collective call together.
    static const double kNoRows = 0;  // H5Dwrite wants a buffer even when nothing is selected
    if (header_.n_global > 0 && H5Dwrite(dset.get(), mem_type, mem_space.get(), file_space,
                                         dxpl_.get(), n_rows == 0 ? &kNoRows : values) < 0)
      error = hdf5_error("writing dataset " + name);
    if (error.empty() && !dset.close()) error = hdf5_error("closing dataset " + name);
    agree(comm_, final_path_, error);
  }

  void close() {
    const bool ok = file_.close();
    agree(comm_, final_path_, ok ? "" : hdf5_error("closing the file"));
  }

 private:
  // The file dataspace with this rank's rows selected, built once per row width and shared by
  // all datasets of that width (H5Dcreate2 takes only its extent).
  hid_t selection(int components) {
    auto [it, inserted] = selections_.try_emplace(components, H5I_INVALID_HID, H5Sclose);
    if (inserted) {
      it->second.reset(row_selection(header_.n_global, components, runs_));
      agree(comm_, final_path_, it->second.valid() ? "" : hdf5_error("selecting rows"));
    }
    return it->second.get();
  }

  MPI_Comm comm_;
  const fs::path& final_path_;
  const SnapshotHeader& header_;
  std::vector<Run> runs_;
  std::map<int, H5Id> selections_;
  H5Id fapl_;
  H5Id fcpl_;
  H5Id dcpl_;
  H5Id dxpl_;
  H5Id file_;
};

// ---------------------------------------------------------------------------------------------
// Exchange into contiguous blocks

// First id of rank r's block in the exchanged layout: rank r writes [begin(r), begin(r + 1)).
std::uint64_t block_begin(std::uint64_t n, int size, int r) {
  const auto ranks = static_cast<std::uint64_t>(size);
  const auto ur = static_cast<std::uint64_t>(r);
  return ur * (n / ranks) + std::min(ur, n % ranks);
}

// Moves rows from the caller's layout (any ids on any rank) to one block of ids per rank, as a
// plan: the counts per destination are taken once from the sorted ids, then each field moves
// with one MPI_Alltoallv of whole rows and is scattered into id order. Two buffers of the widest
// field serve every field: rows are packed into `rows_`, received into `received_`, and put in id
// order back into `rows_` (free again once sent), where HDF5 writes them from. Only local work in
// the constructor (it may throw std::bad_alloc, which the caller agrees on before any collective).
class BlockExchange {
 public:
  BlockExchange(MPI_Comm comm, std::uint64_t n_global, std::span<const std::uint64_t> sorted_ids,
                int widest)
      : comm_(comm), sorted_ids_(sorted_ids) {
    int rank = 0;
    int size = 1;
    MPI_Comm_rank(comm, &rank);
    MPI_Comm_size(comm, &size);
    begin_ = block_begin(n_global, size, rank);
    block_rows_ = block_begin(n_global, size, rank + 1) - begin_;
    // MPI counts and displacements are ints (in rows, thanks to the row datatypes).
    if (sorted_ids.size() > INT_MAX || block_rows_ > INT_MAX) {
      error_ = "more than " + std::to_string(INT_MAX) + " rows on one rank";
      return;
    }
    const auto ranks = static_cast<std::size_t>(size);
    send_counts_.assign(ranks, 0);
    send_offsets_.assign(ranks, 0);
    recv_counts_.assign(ranks, 0);
    recv_offsets_.assign(ranks, 0);
    // The ids are sorted, so the rows for each destination are one consecutive range.
    auto from = sorted_ids.begin();
    for (int d = 0; d < size; ++d) {
      const auto to = std::lower_bound(from, sorted_ids.end(), block_begin(n_global, size, d + 1));
      send_offsets_[static_cast<std::size_t>(d)] = static_cast<int>(from - sorted_ids.begin());
      send_counts_[static_cast<std::size_t>(d)] = static_cast<int>(to - from);
      from = to;
    }
    const auto width = static_cast<std::size_t>(widest);
    rows_.resize(std::max<std::size_t>(sorted_ids.size(), block_rows_) * width);
    received_.resize(block_rows_ * width);
    received_ids_.resize(block_rows_);
    block_ids_.resize(block_rows_);
  }
  BlockExchange(const BlockExchange&) = delete;
  BlockExchange& operator=(const BlockExchange&) = delete;

  const std::string& error() const { return error_; }
  std::uint64_t begin() const { return begin_; }
  std::size_t rows() const { return static_cast<std::size_t>(block_rows_); }
  // Where a caller packs its rows in id order before move() (any field's width fits).
  double* pack_buffer() { return rows_.data(); }

  // Collective: the counts, then the ids themselves; returns the block's ids in id order.
  const std::uint64_t* move_ids() {
    MPI_Alltoall(send_counts_.data(), 1, MPI_INT, recv_counts_.data(), 1, MPI_INT, comm_);
    int offset = 0;
    for (std::size_t s = 0; s < recv_counts_.size(); ++s) {
      recv_offsets_[s] = offset;
      offset += recv_counts_[s];
    }
    MPI_Alltoallv(sorted_ids_.data(), send_counts_.data(), send_offsets_.data(), MPI_UINT64_T,
                  received_ids_.data(), recv_counts_.data(), recv_offsets_.data(), MPI_UINT64_T,
                  comm_);
    // The global check proved that the block's ids are exactly [begin, begin + rows), so every
    // row of the block is written once.
    for (std::size_t k = 0; k < received_ids_.size(); ++k)
      block_ids_[received_ids_[k] - begin_] = received_ids_[k];
    return block_ids_.data();
  }

  // Collective: `rows` (this rank's rows in ascending id order, `width` values each; the pack
  // buffer or the caller's own) to their block; returns the block's rows in id order, valid
  // until the next move().
  const double* move(const double* rows, int width) {
    MPI_Datatype row = MPI_DATATYPE_NULL;
    MPI_Type_contiguous(width, MPI_DOUBLE, &row);
    MPI_Type_commit(&row);
    MPI_Alltoallv(rows, send_counts_.data(), send_offsets_.data(), row, received_.data(),
                  recv_counts_.data(), recv_offsets_.data(), row, comm_);
    MPI_Type_free(&row);
    // Received rows come grouped by source rank, each group in id order: a scatter whose
    // writes run along the groups' runs of consecutive ids (an in-place cycle walk over the
    // permutation was 10x slower, one cache and TLB miss per row).
    const auto w = static_cast<std::size_t>(width);
    double* out = rows_.data();
    for (std::size_t k = 0; k < received_ids_.size(); ++k)
      std::copy_n(received_.data() + k * w, w, out + (received_ids_[k] - begin_) * w);
    return out;
  }

 private:
  MPI_Comm comm_;
  std::span<const std::uint64_t> sorted_ids_;
  std::uint64_t begin_ = 0;
  std::uint64_t block_rows_ = 0;
  std::string error_;
  std::vector<int> send_counts_, send_offsets_, recv_counts_, recv_offsets_;
  std::vector<double> rows_, received_;
  std::vector<std::uint64_t> received_ids_, block_ids_;
};

// Writes the attributes and every dataset; `rows_of(field)` gives the field's rows that this
// rank writes, in ascending id order, `ids` those rows' ids, `runs` the ids as runs.
template <class RowsOf>
void write_contents(MPI_Comm comm, const fs::path& file, const fs::path& tmp,
                    const SnapshotHeader& header, std::vector<Run> runs,
                    const std::vector<SnapshotField>& fields, std::size_t n_rows, RowsOf&& rows_of,
                    const std::uint64_t* ids) {
  SnapshotFile out(comm, file, tmp, header, std::move(runs));
  const std::int64_t step = header.step;
  const int dimension = header.dimension;
  out.attribute("time", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &header.time);
  out.attribute("step", H5T_STD_I64LE, H5T_NATIVE_INT64, &step);
  out.attribute("dimension", H5T_STD_I32LE, H5T_NATIVE_INT, &dimension);
  for (const SnapshotField& f : fields)
    out.dataset(f.name, f.components, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, rows_of(f), n_rows);
  out.dataset("id", 1, H5T_STD_U64LE, H5T_NATIVE_UINT64, ids, n_rows);
  out.close();
}

// Copies field `f`'s local rows into `packed` in ascending id order (or points at them when
// they already are).
const double* sorted_rows_of(const SnapshotField& f, const SortedRows& rows, double* packed) {
  if (rows.identity) return f.data.data();
  const auto width = static_cast<std::size_t>(f.components);
  for (std::size_t k = 0; k < rows.order.size(); ++k)
    std::copy_n(f.data.data() + rows.order[k] * width, width, packed + k * width);
  return packed;
}

// ---------------------------------------------------------------------------------------------
// XDMF

std::string xml_escape(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (const char c : s) {
    if (c == '&')
      out += "&amp;";
    else if (c == '<')
      out += "&lt;";
    else if (c == '>')
      out += "&gt;";
    else if (c == '"')
      out += "&quot;";
    else if (c == '\'')
      out += "&apos;";
    else
      out += c;
  }
  return out;
}

// The index rewritten whole, durably (io::write_file_durable), so it is always valid, whatever
// moment the run dies at.
void write_atomically(const fs::path& file, const std::string& text) {
  try {
    write_file_durable(file, text);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error("XdmfSeries " + file.string() + ": " + e.what());
  }
}

}  // namespace

// -----------------------------------------------------------------------------------------------

void write_snapshot(const std::filesystem::path& file, MPI_Comm comm, const SnapshotHeader& header,
                    std::span<const std::uint64_t> ids, const std::vector<SnapshotField>& fields) {
  const QuietHdf5Errors quiet;
  // Local work that can fail (bad input, or memory) ends in agree(), so that a failure on one
  // rank never leaves the others waiting in a collective call.
  SortedRows rows;
  std::vector<Run> runs;
  int widest = 0;
  std::string error;
  try {
    rows = sort_rows(ids);
    error = check_local(header, ids, rows, fields);
    if (error.empty()) {
      runs = id_runs(ids, rows);
      for (const SnapshotField& f : fields) widest = std::max(widest, f.components);
    }
  } catch (const std::bad_alloc&) {
    error = "out of memory preparing " + std::to_string(ids.size()) + " rows";
  }
  agree(comm, file, error);
  const int scattered_ranks = check_global(comm, file, header, ids, fields, runs.size() > 1);

  // Written under a temporary name and renamed once complete: a crash mid-write never leaves a
  // partial file under the final name.
  fs::path tmp = file;
  tmp += ".tmp";
  int rank = 0;
  MPI_Comm_rank(comm, &rank);
  try {
    const std::uint64_t* sorted_ids = rows.identity ? ids.data() : rows.ids.data();
    if (scattered_ranks == 0) {
      // Every rank holds one run of ids (or none): each writes its own rows where they are.
      std::vector<double> packed;
      try {
        if (!rows.identity) packed.resize(ids.size() * static_cast<std::size_t>(widest));
      } catch (const std::bad_alloc&) {
        error = "out of memory packing " + std::to_string(ids.size()) + " rows";
      }
      agree(comm, file, error);
      const auto rows_of = [&](const SnapshotField& f) {
        return sorted_rows_of(f, rows, packed.data());
      };
      write_contents(comm, file, tmp, header, std::move(runs), fields, ids.size(), rows_of,
                     sorted_ids);
    } else {
      // Rows scattered over the id range: exchanged into one block per rank, written as one
      // hyperslab each.
      std::optional<BlockExchange> plan;
      try {
        plan.emplace(comm, header.n_global, std::span(sorted_ids, ids.size()), widest);
        error = plan->error();
      } catch (const std::bad_alloc&) {
        error = "out of memory preparing the exchange of " + std::to_string(ids.size()) + " rows";
      }
      agree(comm, file, error);
      const std::uint64_t* block_ids = plan->move_ids();
      std::vector<Run> block;
      if (plan->rows() > 0) block.push_back({plan->begin(), plan->rows()});
      const auto rows_of = [&](const SnapshotField& f) {
        return plan->move(sorted_rows_of(f, rows, plan->pack_buffer()), f.components);
      };
      write_contents(comm, file, tmp, header, std::move(block), fields, plan->rows(), rows_of,
                     block_ids);
    }
  } catch (const std::runtime_error&) {
    // Every rank is here (agree throws everywhere) and every handle is closed.
    MPI_Barrier(comm);
    std::error_code ignored;
    if (rank == 0) fs::remove(tmp, ignored);
    throw;
  }
  if (rank == 0) {
    std::error_code ec;
    fs::rename(tmp, file, ec);
    if (ec) {
      error = "cannot rename " + tmp.string() + ": " + ec.message();
      std::error_code ignored;
      fs::remove(tmp, ignored);
    }
  }
  agree(comm, file, error);  // also orders the rename before any rank returns
}

XdmfSeries::XdmfSeries(std::filesystem::path xdmf_file, int dimension,
                       std::vector<std::pair<std::string, int>> fields)
    : file_(std::move(xdmf_file)), dimension_(dimension), fields_(std::move(fields)) {
  const std::string where = "XdmfSeries " + file_.string() + ": ";
  if (dimension_ != 2 && dimension_ != 3)
    throw std::invalid_argument(where + "dimension must be 2 or 3, got " +
                                std::to_string(dimension_));
  bool has_position = false;
  for (const auto& [name, components] : fields_) {
    if (name.empty() || name == "id" || components < 1)
      throw std::invalid_argument(where + "bad field '" + name + "' with " +
                                  std::to_string(components) + " components");
    if (name == "position") {
      if (components != dimension_)
        throw std::invalid_argument(where + "position has " + std::to_string(components) +
                                    " components in " + std::to_string(dimension_) + "D");
      has_position = true;
    }
  }
  if (!has_position) throw std::invalid_argument(where + "no \"position\" field for the geometry");
}

void XdmfSeries::add(const Entry& entry) {
  const std::string where = "XdmfSeries " + file_.string() + ": ";
  if (entry.h5_name.empty() || entry.h5_name.find(':') != std::string::npos)
    throw std::invalid_argument(where + "h5 name '" + entry.h5_name +
                                "' is empty or holds ':' (XDMF's file:/dataset separator)");
  if (!entries_.empty() && !(entry.time > entries_.back().time))
    throw std::invalid_argument(where + "time " + exact_double(entry.time) + " does not follow " +
                                exact_double(entries_.back().time));
  entries_.push_back(entry);

  // XDMF 3, read by ParaView's Xdmf3 readers and its legacy XDMF reader alike:
  //  - Polyvertex cells, one per particle, whose connectivity is the "id" dataset (row i holds
  //    i). Without connectivity the Xdmf3 reader builds no cells at all. It is declared signed
  //    Int 8 because the legacy reader knows no 64-bit unsigned type; HDF5 converts on read.
  //  - 2- and 3-component fields are "Vector" with Dimensions "n c". Checked with ParaView 5.11:
  //    for 2D vectors the legacy reader pads z = 0 and makes them the active vectors (glyphs
  //    work as in 3D), the Xdmf3 readers give a 2-component array. Other widths are "Matrix",
  //    which every reader turns into a c-component point array.
  std::ostringstream x;
  x << "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n"
    << "<Xdmf xmlns:xi=\"http://www.w3.org/2001/XInclude\" Version=\"3.0\">\n"
    << "  <Domain>\n"
    << "    <Grid Name=\"particles\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (const Entry& e : entries_) {
    const std::string n = std::to_string(e.n_global);
    const std::string h5 = xml_escape(e.h5_name);
    const auto item = [&](const std::string& dims, const char* type, const std::string& dataset) {
      return "<DataItem Dimensions=\"" + dims + "\" " + type + " Format=\"HDF\">" + h5 + ":/" +
             xml_escape(dataset) + "</DataItem>";
    };
    const char* float8 = "NumberType=\"Float\" Precision=\"8\"";
    x << "      <Grid Name=\"" << xml_escape(fs::path(e.h5_name).stem().string())
      << "\" GridType=\"Uniform\">\n"
      << "        <Time Value=\"" << exact_double(e.time) << "\"/>\n"
      << "        <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" << n
      << "\" NodesPerElement=\"1\">\n"
      << "          " << item(n, "NumberType=\"Int\" Precision=\"8\"", "id") << "\n"
      << "        </Topology>\n"
      << "        <Geometry GeometryType=\"" << (dimension_ == 2 ? "XY" : "XYZ") << "\">\n"
      << "          " << item(n + " " + std::to_string(dimension_), float8, "position") << "\n"
      << "        </Geometry>\n";
    for (const auto& [name, components] : fields_) {
      if (name == "position") continue;  // it is the geometry
      const char* type = components == 1                      ? "Scalar"
                         : components == 2 || components == 3 ? "Vector"
                                                              : "Matrix";
      const std::string dims = components == 1 ? n : n + " " + std::to_string(components);
      x << "        <Attribute Name=\"" << xml_escape(name) << "\" AttributeType=\"" << type
        << "\" Center=\"Node\">\n"
        << "          " << item(dims, float8, name) << "\n"
        << "        </Attribute>\n";
    }
    x << "        <Attribute Name=\"id\" AttributeType=\"Scalar\" Center=\"Node\">\n"
      << "          " << item(n, "NumberType=\"UInt\" Precision=\"8\"", "id") << "\n"
      << "        </Attribute>\n"
      << "      </Grid>\n";
  }
  x << "    </Grid>\n"
    << "  </Domain>\n"
    << "</Xdmf>\n";
  try {
    write_atomically(file_, x.str());
  } catch (...) {
    entries_.pop_back();  // the file on disk still holds the entries before this one
    throw;
  }
}

}  // namespace sph::io
