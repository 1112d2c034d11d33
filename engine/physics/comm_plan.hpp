// The communication layer as the solver sees it: plans and the typed fields moved with them, as
// Cabana's Halo and Distributor. A plan is built once from export ids and ranks (the comm layer
// decides which particles go where from its decomposition and exchanges the counts), then any
// set of fields moves with it. No MPI here: comm/ executes the plans; the solver owns them,
// keeps them in step with its storage order (CommPlan::permute) and is never called back.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <vector>

#include "core/exact_sum.hpp"

namespace sph {

// Columns of the particle store (struct of arrays), moved element by element as raw bytes: a
// 64-bit key stays a 64-bit integer and a flag a byte. An element's record is its columns in the
// order they were added; only pack and unpack know that layout.
class FieldSet {
 public:
  template <class T>
  FieldSet& add(std::vector<T>& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    cols_.push_back({&v, sizeof(T), &pack_of<T>, &unpack_of<T>, &compact_of<T>, &resize_of<T>});
    bytes_ += sizeof(T);
    return *this;
  }
  template <class T, std::size_t N>
  FieldSet& add(std::array<std::vector<T>, N>& v) {
    for (auto& c : v) add(c);
    return *this;
  }
  std::size_t bytes() const { return bytes_; }  // per element
  // The records of elements ids[0..), one after another, into out (ids.size() * bytes()).
  void pack(const std::vector<std::uint32_t>& ids, std::byte* out) const {
    std::size_t at = 0;
    for (const Column& c : cols_) {
      c.pack(c.v, ids, out + at, bytes_);
      at += c.size;
    }
  }
  // The inverse: record e of `in` to element slots[e].
  void unpack(const std::vector<std::uint32_t>& slots, const std::byte* in) {
    std::size_t at = 0;
    for (const Column& c : cols_) {
      c.unpack(c.v, slots, in + at, bytes_);
      at += c.size;
    }
  }
  // Element keep[k] to slot k, in place (keep ascending, so no element is overwritten before it
  // moves), then n elements in all (a migration's kept elements, then room for its arrivals).
  void compact(const std::vector<std::uint32_t>& keep, std::size_t n) {
    for (const Column& c : cols_) {
      c.compact(c.v, keep);
      c.resize(c.v, n);
    }
  }
  void resize(std::size_t n) {
    for (const Column& c : cols_) c.resize(c.v, n);
  }

 private:
  using Ids = std::vector<std::uint32_t>;
  struct Column {
    void* v;
    std::size_t size;
    void (*pack)(const void*, const Ids&, std::byte*, std::size_t);
    void (*unpack)(void*, const Ids&, const std::byte*, std::size_t);
    void (*compact)(void*, const Ids&);
    void (*resize)(void*, std::size_t);
  };
  // One column's copies, typed: a fixed-size memcpy per element compiles to a move (a copy of
  // runtime size was a libc call per element and column, most of a 2-rank rebuild's cost).
  template <class T>
  static void pack_of(const void* v, const Ids& ids, std::byte* out, std::size_t stride) {
    const T* d = static_cast<const std::vector<T>*>(v)->data();
    for (std::size_t e = 0; e < ids.size(); ++e) std::memcpy(out + e * stride, d + ids[e], sizeof(T));
  }
  template <class T>
  static void unpack_of(void* v, const Ids& slots, const std::byte* in, std::size_t stride) {
    T* d = static_cast<std::vector<T>*>(v)->data();
    for (std::size_t e = 0; e < slots.size(); ++e) std::memcpy(d + slots[e], in + e * stride, sizeof(T));
  }
  template <class T>
  static void compact_of(void* v, const Ids& keep) {
    T* d = static_cast<std::vector<T>*>(v)->data();
    for (std::size_t k = 0; k < keep.size(); ++k) d[k] = d[keep[k]];
  }
  template <class T>
  static void resize_of(void* v, std::size_t n) {
    static_cast<std::vector<T>*>(v)->resize(n);
  }
  std::vector<Column> cols_;
  std::size_t bytes_ = 0;
};

// A plan between this rank and the ranks it talks to: exports[k] lists the local elements sent to
// ranks[k], imports[k] the local slots where the elements received from ranks[k] land, in the
// order they were sent. A halo plan's slots follow the owned elements; a refresh plan is a halo
// plan restricted to the elements whose values change (subset).
struct CommPlan {
  std::vector<int> ranks;
  std::vector<std::vector<std::uint32_t>> exports, imports;

  std::size_t import_count() const {
    std::size_t n = 0;
    for (const auto& v : imports) n += v.size();
    return n;
  }
  // The storage was reordered: order[k] is the old index of the element now at k.
  void permute(const std::vector<std::uint32_t>& order) {
    std::vector<std::uint32_t> where(order.size());
    for (std::size_t k = 0; k < order.size(); ++k) where[order[k]] = static_cast<std::uint32_t>(k);
    for (auto* lists : {&exports, &imports})
      for (auto& l : *lists)
        for (auto& i : l) i = where[i];
  }
  // The plan for the exports and import slots i with keep(i) (sender and receiver must agree on
  // which, element by element).
  template <class Keep>
  CommPlan subset(Keep&& keep) const {
    CommPlan s;
    s.ranks = ranks;
    s.exports.resize(ranks.size());
    s.imports.resize(ranks.size());
    for (std::size_t k = 0; k < ranks.size(); ++k) {
      for (const std::uint32_t i : exports[k])
        if (keep(i)) s.exports[k].push_back(i);
      for (const std::uint32_t i : imports[k])
        if (keep(i)) s.imports[k].push_back(i);
    }
    return s;
  }
};

// A migration plan (Cabana's Distributor): the elements that stay (`keep`, in order) and those
// exported to other ranks; after the move the storage holds the kept elements, then the imports
// (whose slots follow keep.size()). Elements in neither list (halo copies) are dropped.
struct MigrationPlan : CommPlan {
  std::vector<std::uint32_t> keep;
};

// What the solver needs from the communication layer (implemented with MPI in comm/; the
// single-rank run has none). The solver calls these at fixed points of the step; it never sees
// ranks or messages, and the comm layer never calls the solver.
template <int D>
class Communicator {
 public:
  virtual ~Communicator() = default;
  // Migration plan for the n local elements: owned ones (owned[i] != 0) whose position this
  // rank's subdomain no longer holds go to the adjacent one that does; halo copies are dropped.
  // key: the particles' keys, for the message when one jumped past the neighbours.
  virtual MigrationPlan plan_migration(const std::array<const double*, D>& x, const std::uint8_t* owned,
                                       const std::uint64_t* key, std::size_t n) = 0;
  // Moves the fields with a migration plan (one round of messages).
  virtual void migrate(const MigrationPlan& plan, FieldSet& f) = 0;
  // Halo plan for the n owned elements: element p goes to every adjacent subdomain within
  // width[p] of it; the imports land at slots n, n + 1, ... (neighbour by neighbour).
  virtual CommPlan plan_halo(const std::array<const double*, D>& x, const double* width, std::size_t n) = 0;
  // Moves the fields of the exports to the import slots of a plan (the fields already hold
  // them), in two halves so that a caller can overlap the transfer with work that reads no halo
  // data: begin_gather packs and posts the messages, end_gather waits for them and unpacks.
  // group (Solver::Group) names the traffic: its message tag and timing phase.
  virtual void begin_gather(const CommPlan& plan, const FieldSet& f, int group) = 0;
  virtual void end_gather(const CommPlan& plan, FieldSet& f) = 0;
  void gather(const CommPlan& plan, FieldSet& f, int group) {
    begin_gather(plan, f, group);
    end_gather(plan, f);
  }
  // Global maxima of n values, in place (for dt: the speed and the acceleration).
  virtual void max(double* v, int n) = 0;
  // Global sums of exact sums, in place (the fluid's force and torque on the free bodies).
  virtual void sum(std::vector<ExactSum>& v) = 0;
};

}  // namespace sph
