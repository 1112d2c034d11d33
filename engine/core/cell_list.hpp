// Cell list on a fixed global lattice. The lattice is a property of the case (origin, cell size,
// dimensions), never of the decomposition, so every rank sees the same cells and the same
// canonical neighbour order: stencil cells in a fixed order, particles in a cell by their key.
// A rank stores cells only for a window of that lattice: the box of cells its particles occupy
// (Lattice::window). Cells are still found with the global lattice's arithmetic, and row-major
// order restricted to a box is the global order, so a window changes no result.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

namespace sph {

template <int D>
struct Lattice {
  std::array<double, D> origin{};  // lower corner of global cell (0, ..)
  double cell = 1;                 // edge length, >= kernel support
  std::array<int, D> dims{};       // includes one padding layer on every side
  std::array<int, D> offset{};     // a window: global cell coordinates of this lattice's cell (0, ..)

  std::size_t cell_count() const {
    std::size_t n = 1;
    for (int a = 0; a < D; ++a) n *= static_cast<std::size_t>(dims[a]);
    return n;
  }
  // Linear index (x fastest), or cell_count() when the point lies outside the interior cells
  // (the padding layer counts as outside, so every stencil of an interior cell is in range).
  std::uint32_t cell_of(const double* pos) const {
    std::size_t idx = 0, stride = 1;
    for (int a = 0; a < D; ++a) {
      const double f = std::floor((pos[a] - origin[a]) / cell) - offset[a];
      if (!(f >= 1 && f <= dims[a] - 2)) return static_cast<std::uint32_t>(cell_count());
      idx += static_cast<std::size_t>(f) * stride;
      stride *= static_cast<std::size_t>(dims[a]);
    }
    return static_cast<std::uint32_t>(idx);
  }
  // The window of this (global) lattice that holds the given points (n in struct-of-arrays form,
  // plus `extra` ones), with one padding layer on every side; never larger than the lattice.
  // Points outside the lattice's interior stay outside.
  Lattice window(std::size_t n, const std::array<const double*, D>& pos,
                 const std::vector<std::array<double, D>>& extra = {}) const {
    Lattice w = *this;
    for (int a = 0; a < D; ++a) {
      int lo = dims[a] - 2, hi = 1;
      auto include = [&](double x) {
        const double f = std::floor((x - origin[a]) / cell) - offset[a];
        if (!(f >= 1 && f <= dims[a] - 2)) return;
        lo = std::min(lo, static_cast<int>(f));
        hi = std::max(hi, static_cast<int>(f));
      };
      for (std::size_t i = 0; i < n; ++i) include(pos[a][i]);
      for (const auto& p : extra) include(p[static_cast<std::size_t>(a)]);
      if (lo > hi) lo = hi = 1;
      w.offset[a] = offset[a] + lo - 1;
      w.dims[a] = hi - lo + 3;
    }
    return w;
  }
  // Offsets of the first cell of each stencil row (x-runs of three cells), in canonical order.
  std::vector<std::int64_t> row_offsets() const {
    std::vector<std::int64_t> off;
    if constexpr (D == 2) {
      for (int dy = -1; dy <= 1; ++dy) off.push_back(static_cast<std::int64_t>(dy) * dims[0] - 1);
    } else {
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          off.push_back((static_cast<std::int64_t>(dz) * dims[1] + dy) * dims[0] - 1);
    }
    return off;
  }
};

// Sorts particles by (cell, key) with a counting sort followed by an insertion sort inside each
// cell (cells hold a handful of particles and arrive nearly sorted). `start[c]..start[c+1]` is
// then the range of cell c in the sorted order; particles outside the lattice come last.
template <int D>
struct CellList {
  Lattice<D> lattice;
  std::vector<std::uint32_t> start;  // cell_count() + 2 entries
  std::vector<std::uint32_t> order;  // order[k] = old index of the k-th sorted particle
  std::vector<std::uint32_t> cell;   // cell of each particle, in sorted order

  // pos[a][i]: coordinate a of particle i; key[i]: canonical order key.
  void build(std::size_t n, const std::array<const double*, D>& pos, const std::uint64_t* key) {
    const std::size_t nc = lattice.cell_count();
    std::vector<std::uint32_t> c_of(n);
    start.assign(nc + 2, 0);
    for (std::size_t i = 0; i < n; ++i) {
      double p[D];
      for (int a = 0; a < D; ++a) p[a] = pos[a][i];
      c_of[i] = lattice.cell_of(p);
      ++start[c_of[i] + 1];
    }
    for (std::size_t c = 0; c <= nc; ++c) start[c + 1] += start[c];
    order.resize(n);
    cell.resize(n);
    std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
    for (std::size_t i = 0; i < n; ++i) order[fill[c_of[i]]++] = static_cast<std::uint32_t>(i);
    for (std::size_t c = 0; c <= nc; ++c) {
      const std::uint32_t b = start[c], e = start[c + 1];
      for (std::uint32_t k = b + 1; k < e; ++k) {
        const std::uint32_t v = order[k];
        std::uint32_t m = k;
        while (m > b && key[order[m - 1]] > key[v]) {
          order[m] = order[m - 1];
          --m;
        }
        order[m] = v;
      }
      std::fill(cell.begin() + b, cell.begin() + e, static_cast<std::uint32_t>(c));
    }
  }
};

}  // namespace sph
