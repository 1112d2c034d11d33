// Geometry of the solids of a case (issue 13): polygons (2D) and boxes (2D/3D), the ghost lattice
// that fills each to the kernel support, each ghost's interpolation node across the nearest face,
// and which fluid lattice points a solid excludes. Header-only and pure: the case library's
// validator and resource estimate (io/) and the solver (physics/) use the same functions, so the
// particle counts the service is told are the solver's.
#pragma once

#include <algorithm>
#include <limits>
#include <array>
#include <cmath>
#include <cstddef>
#include <optional>
#include <utility>
#include <vector>

#include "io/case.hpp"

namespace sph::geom {

using P2 = std::array<double, 2>;
using V3 = std::array<double, 3>;

// The signed area (positive counter-clockwise) of a simple polygon.
inline double signed_area(const std::vector<P2>& v) {
  double a = 0;
  for (std::size_t i = 0, n = v.size(); i < n; ++i) {
    const P2& p = v[i];
    const P2& q = v[(i + 1) % n];
    a += p[0] * q[1] - q[0] * p[1];
  }
  return 0.5 * a;
}

inline double cross(const P2& o, const P2& a, const P2& b) {
  return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
}

// Whether segments ab and cd share a point (touching counts).
inline bool segments_meet(const P2& a, const P2& b, const P2& c, const P2& d) {
  const double d1 = cross(c, d, a), d2 = cross(c, d, b), d3 = cross(a, b, c), d4 = cross(a, b, d);
  if (((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) && ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0))) return true;
  auto on = [](const P2& p, const P2& q, const P2& r) {  // r on segment pq, given collinear
    return std::min(p[0], q[0]) <= r[0] && r[0] <= std::max(p[0], q[0]) && std::min(p[1], q[1]) <= r[1] &&
           r[1] <= std::max(p[1], q[1]);
  };
  return (d1 == 0 && on(c, d, a)) || (d2 == 0 && on(c, d, b)) || (d3 == 0 && on(a, b, c)) || (d4 == 0 && on(a, b, d));
}

// The first pair of edges (i, j), i < j, that meet although they are not neighbours (edge i runs
// from vertex i to vertex i+1); adjacent edges must share only their common vertex.
inline std::optional<std::pair<std::size_t, std::size_t>> self_intersection(const std::vector<P2>& v) {
  const std::size_t n = v.size();
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n; ++j) {
      const bool adjacent = j == i + 1 || (i == 0 && j == n - 1);
      const P2 &a = v[i], &b = v[(i + 1) % n], &c = v[j], &d = v[(j + 1) % n];
      if (adjacent) {
        // collinear and folding back over each other
        const P2& shared = j == i + 1 ? b : a;
        const P2& far_i = j == i + 1 ? a : b;
        const P2& far_j = j == i + 1 ? d : c;
        if (cross(shared, far_i, far_j) == 0 &&
            (far_i[0] - shared[0]) * (far_j[0] - shared[0]) + (far_i[1] - shared[1]) * (far_j[1] - shared[1]) > 0)
          return std::make_pair(i, j);
        continue;
      }
      if (segments_meet(a, b, c, d)) return std::make_pair(i, j);
    }
  return std::nullopt;
}

// Crossing-number test (points on the boundary may fall either way; callers use the distance).
inline bool inside_polygon(const std::vector<P2>& v, double x, double y) {
  bool in = false;
  for (std::size_t i = 0, n = v.size(), j = n - 1; i < n; j = i++) {
    if ((v[i][1] > y) != (v[j][1] > y)) {
      const double xc = v[j][0] + (y - v[j][1]) * (v[i][0] - v[j][0]) / (v[i][1] - v[j][1]);
      if (x < xc) in = !in;
    }
  }
  return in;
}

// The nearest point of a polygon's boundary to an inside point p, and the ghost's interpolation
// node: the mirror image 2q - p across the nearest face (Marrone et al. 2011). A point as near
// (to `tie`) to two faces that meet at a vertex (the bisector of a convex corner) takes the node
// across that vertex, 2v - p. normal: unit vector from p towards its node (out of the solid).
struct Nearest {
  double dist = 0;
  V3 node{};
  V3 normal{};
};

// `wet` (optional, one flag per edge, see wet_faces) leaves out the dry faces: a point then takes
// its node across the nearest wet face, and its dist is to that face.
inline Nearest nearest_polygon(const std::vector<P2>& v, const P2& p, double tie,
                               const std::vector<char>* wet = nullptr) {
  const std::size_t n = v.size();
  std::vector<double> dist(n, INFINITY);
  std::vector<P2> foot(n);
  double best = INFINITY;
  for (std::size_t i = 0; i < n; ++i) {
    if (wet && !(*wet)[i]) continue;
    const P2& a = v[i];
    const P2& b = v[(i + 1) % n];
    const double ex = b[0] - a[0], ey = b[1] - a[1];
    double t = ((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / (ex * ex + ey * ey);
    t = std::clamp(t, 0.0, 1.0);
    foot[i] = {a[0] + t * ex, a[1] + t * ey};
    dist[i] = std::hypot(p[0] - foot[i][0], p[1] - foot[i][1]);
    best = std::min(best, dist[i]);
  }
  std::size_t first = n;
  P2 q{};
  bool vertex = false;
  for (std::size_t i = 0; i < n && !vertex; ++i) {
    if (dist[i] > best + tie) continue;
    if (first == n) {
      first = i;
      q = foot[i];
    }
    const std::size_t next = (i + 1) % n;  // edges i and next share vertex i+1
    if (dist[next] <= best + tie && next != i) {
      q = v[next];
      vertex = true;
    }
  }
  Nearest out;
  out.dist = best;
  out.node = {2 * q[0] - p[0], 2 * q[1] - p[1], 0};
  const double nx = out.node[0] - p[0], ny = out.node[1] - p[1], nn = std::hypot(nx, ny);
  if (nn > 0) out.normal = {nx / nn, ny / nn, 0};
  return out;
}

// The same for an axis-aligned box in D dimensions: the nearest face, or every face tied with it
// (an edge or a corner, one face per axis: the lower when both are). `wet`: 2 D flags, face
// 2a (the min side of axis a) and 2a + 1 (the max side), as wet_faces gives them.
inline Nearest nearest_box(const io::Box& b, int D, const V3& p, double tie,
                           const std::vector<char>* wet = nullptr) {
  const auto is_wet = [&](int face) { return !wet || (*wet)[static_cast<std::size_t>(face)]; };
  double best = INFINITY;
  for (int a = 0; a < D; ++a) {
    if (is_wet(2 * a)) best = std::min(best, p[a] - b.min[a]);
    if (is_wet(2 * a + 1)) best = std::min(best, b.max[a] - p[a]);
  }
  Nearest out;
  out.dist = best;
  out.node = p;
  for (int a = 0; a < D; ++a) {
    if (is_wet(2 * a) && p[a] - b.min[a] <= best + tie) out.node[a] = 2 * b.min[a] - p[a];
    else if (is_wet(2 * a + 1) && b.max[a] - p[a] <= best + tie) out.node[a] = 2 * b.max[a] - p[a];
  }
  double nn = 0;
  for (int a = 0; a < D; ++a) nn += (out.node[a] - p[a]) * (out.node[a] - p[a]);
  nn = std::sqrt(nn);
  if (nn > 0)
    for (int a = 0; a < D; ++a) out.normal[a] = (out.node[a] - p[a]) / nn;
  return out;
}

// Bounding box of a solid at rest.
inline io::Box bounds(const io::SolidSpec& s, int D) {
  if (s.is_box) return s.box;
  io::Box b;
  b.min = {INFINITY, INFINITY, 0};
  b.max = {-INFINITY, -INFINITY, 0};
  for (const auto& v : s.vertices)
    for (int a = 0; a < 2; ++a) {
      b.min[a] = std::min(b.min[a], v[a]);
      b.max[a] = std::max(b.max[a], v[a]);
    }
  (void)D;
  return b;
}

// Reference point at rest (gauges S_x, S_y): the polygon's area centroid, the box's centre.
inline V3 reference_point(const io::SolidSpec& s, int D) {
  V3 c{0, 0, 0};
  if (s.is_box) {
    for (int a = 0; a < D; ++a) c[a] = 0.5 * (s.box.min[a] + s.box.max[a]);
    return c;
  }
  const auto& v = s.vertices;
  const double A = signed_area(v);
  for (std::size_t i = 0, n = v.size(); i < n; ++i) {
    const P2& p = v[i];
    const P2& q = v[(i + 1) % n];
    const double w = p[0] * q[1] - q[0] * p[1];
    c[0] += (p[0] + q[0]) * w;
    c[1] += (p[1] + q[1]) * w;
  }
  c[0] /= 6 * A;
  c[1] /= 6 * A;
  return c;
}

// Displacement of a tabulated motion at t: linear between entries, held before the first and
// after the last. vel: the slope of the segment (0 outside the table).
inline V3 table_displacement(const io::SolidMotion& m, double t, V3* vel = nullptr) {
  V3 d{0, 0, 0}, u{0, 0, 0};
  const auto& T = m.t;
  if (!T.empty()) {
    std::size_t k = 0;
    if (t <= T.front()) {
      for (int a = 0; a < 3; ++a) d[a] = m.disp[a].empty() ? 0 : m.disp[a].front();
    } else if (t >= T.back()) {
      for (int a = 0; a < 3; ++a) d[a] = m.disp[a].empty() ? 0 : m.disp[a].back();
    } else {
      k = static_cast<std::size_t>(std::upper_bound(T.begin(), T.end(), t) - T.begin()) - 1;
      const double w = (t - T[k]) / (T[k + 1] - T[k]);
      for (int a = 0; a < 3; ++a) {
        if (m.disp[a].empty()) continue;
        d[a] = m.disp[a][k] + w * (m.disp[a][k + 1] - m.disp[a][k]);
        u[a] = (m.disp[a][k + 1] - m.disp[a][k]) / (T[k + 1] - T[k]);
      }
    }
  }
  if (vel) *vel = u;
  return d;
}

// Displacement at t = 0, for the initial fluid (pistons and lifts start at rest; a table may not).
inline V3 initial_displacement(const io::SolidMotion& m) {
  if (m.kind == "table") return table_displacement(m, 0.0);
  return {0, 0, 0};
}

// Whether a solid's motion keeps it from moving along `axis` (it stays on a plane x_axis = const).
inline bool keeps_axis(const io::SolidMotion& m, int axis) {
  if (m.kind == "fixed") return true;
  if (m.kind == "piston" || m.kind == "piston_focused") return axis != 0;  // pistons move along +x
  if (m.kind == "lift") return axis != 1;                                  // lifts along +y
  if (m.kind == "table") {
    for (const double v : m.disp[static_cast<std::size_t>(axis)])
      if (v != 0) return false;
    return true;
  }
  return false;  // a free body may leave any wall
}

// The wet faces of a solid (one flag per polygon edge, or 2 D box faces as nearest_box takes them).
// A face is dry when it lies on a tank wall and the motion keeps it there: a piston's foot on the
// floor, a fixed block against a side wall. No fluid lies across it, so its mirror nodes would fall
// in the wall and read nothing; the ghosts nearest it take their nodes across the nearest wet face
// instead, so the fluid in the corner between the solid and the wall is held by the solid's
// pressure (before this, the paddle's foot let particles in: issue 13's crossings). A lift gate's
// foot is wet: it leaves the floor. The open top is no wall.
inline std::vector<char> wet_faces(const io::SolidSpec& s, int D, const io::Box& tank, bool open_top, double tie) {
  constexpr int vert = 1;
  const auto on_wall = [&](int a, double c0, double c1) {
    if (!keeps_axis(s.motion, a)) return false;
    const bool lo = std::abs(c0 - tank.min[a]) <= tie && std::abs(c1 - tank.min[a]) <= tie;
    const bool hi = !(open_top && a == vert) && std::abs(c0 - tank.max[a]) <= tie && std::abs(c1 - tank.max[a]) <= tie;
    return lo || hi;
  };
  std::vector<char> wet;
  if (s.is_box) {
    for (int a = 0; a < D; ++a) {
      wet.push_back(!on_wall(a, s.box.min[a], s.box.min[a]));
      wet.push_back(!on_wall(a, s.box.max[a], s.box.max[a]));
    }
    return wet;
  }
  const std::size_t n = s.vertices.size();
  for (std::size_t i = 0; i < n; ++i) {
    const P2& a = s.vertices[i];
    const P2& b = s.vertices[(i + 1) % n];
    wet.push_back(!(on_wall(0, a[0], b[0]) || on_wall(1, a[1], b[1])));
  }
  return wet;
}

// One ghost site of a solid, in the rest frame: position, interpolation node, outward normal.
struct Site {
  V3 pos{};
  V3 node{};
  V3 normal{};
};

// The ghost lattice of a solid: the points (anchor + (i + 1/2) dx) inside it within `depth` of its
// boundary, anchored at the first vertex (polygon) or the lower corner (box), so a face on the
// fluid's lattice lines has its ghosts on the same lattice as the tank's walls. Row-major (x
// fastest), a fixed order: the ghost ids follow it.
inline std::vector<Site> solid_sites(const io::SolidSpec& s, int D, double dx, double depth,
                                     const std::vector<char>* wet = nullptr) {
  std::vector<Site> out;
  const io::Box bb = bounds(s, D);
  V3 anchor{0, 0, 0};
  if (s.is_box) anchor = s.box.min;
  else anchor = {s.vertices[0][0], s.vertices[0][1], 0};
  std::array<long, 3> lo{0, 0, 0}, n{1, 1, 1};
  for (int a = 0; a < D; ++a) {
    lo[a] = static_cast<long>(std::floor((bb.min[a] - anchor[a]) / dx)) - 1;
    n[a] = static_cast<long>(std::ceil((bb.max[a] - anchor[a]) / dx)) + 1 - lo[a];
  }
  const double tie = 1e-9 * dx;
  for (long k = 0; k < n[2]; ++k)
    for (long j = 0; j < n[1]; ++j)
      for (long i = 0; i < n[0]; ++i) {
        const std::array<long, 3> idx{i, j, k};
        V3 p{0, 0, 0};
        for (int a = 0; a < D; ++a) p[a] = anchor[a] + (static_cast<double>(lo[a] + idx[a]) + 0.5) * dx;
        Nearest nr;
        if (s.is_box) {
          bool in = true;
          for (int a = 0; a < D; ++a) in = in && p[a] > bb.min[a] && p[a] < bb.max[a];
          if (!in) continue;
          nr = nearest_box(s.box, D, p, tie, wet);
        } else {
          if (!inside_polygon(s.vertices, p[0], p[1])) continue;
          nr = nearest_polygon(s.vertices, {p[0], p[1]}, tie, wet);
        }
        if (!(nr.dist > tie) || nr.dist >= depth) continue;
        out.push_back({p, nr.node, nr.normal});
      }
  return out;
}

// A rigid placement (issue 14): rest point p goes to c0 + d + R(theta) (p - c0), c0 the rest
// reference point. theta = 0 is the plain translation p + d (the prescribed motions' arithmetic).
struct Placement {
  V3 c0{0, 0, 0}, d{0, 0, 0};
  double theta = 0, cos_t = 1, sin_t = 0;
  Placement() = default;
  Placement(const V3& c, const V3& disp, double th)
      : c0(c), d(disp), theta(th), cos_t(th != 0 ? std::cos(th) : 1.0), sin_t(th != 0 ? std::sin(th) : 0.0) {}
  bool rotated() const { return theta != 0; }
  // rest -> placed, for a point and for a direction
  template <class P>
  void point(const P& p, P& out, int D) const {
    if (!rotated()) {
      for (int a = 0; a < D; ++a) out[a] = p[a] + d[a];
      return;
    }
    const double rx = p[0] - c0[0], ry = p[1] - c0[1];
    out[0] = c0[0] + d[0] + (cos_t * rx - sin_t * ry);
    out[1] = c0[1] + d[1] + (sin_t * rx + cos_t * ry);
    for (int a = 2; a < D; ++a) out[a] = p[a] + d[a];
  }
  template <class P>
  void direction(const P& v, P& out, int D) const {
    for (int a = 0; a < D; ++a) out[a] = v[a];
    if (!rotated()) return;
    out[0] = cos_t * v[0] - sin_t * v[1];
    out[1] = sin_t * v[0] + cos_t * v[1];
  }
  // placed -> rest
  template <class P>
  void inverse_point(const P& p, P& out, int D) const {
    if (!rotated()) {
      for (int a = 0; a < D; ++a) out[a] = p[a] - d[a];
      return;
    }
    const double rx = p[0] - c0[0] - d[0], ry = p[1] - c0[1] - d[1];
    out[0] = c0[0] + (cos_t * rx + sin_t * ry);
    out[1] = c0[1] + (-sin_t * rx + cos_t * ry);
    for (int a = 2; a < D; ++a) out[a] = p[a] - d[a];
  }
};

// The bounding box of a solid with a placement.
inline io::Box placed_bounds(const io::SolidSpec& s, int D, const Placement& pl) {
  io::Box b = bounds(s, D);
  if (!pl.rotated() || s.is_box) {
    for (int a = 0; a < D; ++a) {
      b.min[a] += pl.d[a];
      b.max[a] += pl.d[a];
    }
    return b;
  }
  b.min = {INFINITY, INFINITY, 0};
  b.max = {-INFINITY, -INFINITY, 0};
  for (const auto& v : s.vertices) {
    P2 q{};
    pl.point(v, q, 2);
    for (int a = 0; a < 2; ++a) {
      b.min[a] = std::min(b.min[a], q[a]);
      b.max[a] = std::max(b.max[a], q[a]);
    }
  }
  return b;
}

// Whether a point lies inside a solid displaced by `d` (the crossing test).
// The nearest point c of a solid's boundary (its rest frame) to a point p outside it, and the
// squared distance |p - c|² (the wall contact layer's normal runs from c to p).
inline double nearest_boundary_point(const io::SolidSpec& s, int D, const double* p, double* c) {
  if (s.is_box) {
    double d2 = 0;
    for (int a = 0; a < D; ++a) {
      c[a] = std::clamp(p[a], s.box.min[a], s.box.max[a]);
      d2 += (p[a] - c[a]) * (p[a] - c[a]);
    }
    return d2;
  }
  double d2 = std::numeric_limits<double>::infinity();
  const auto& v = s.vertices;
  for (std::size_t e = 0; e < v.size(); ++e) {
    const auto& v0 = v[e];
    const auto& v1 = v[(e + 1) % v.size()];
    const double ex = v1[0] - v0[0], ey = v1[1] - v0[1], len2 = ex * ex + ey * ey;
    const double t = len2 > 0 ? std::clamp(((p[0] - v0[0]) * ex + (p[1] - v0[1]) * ey) / len2, 0.0, 1.0) : 0.0;
    const double cx = v0[0] + t * ex, cy = v0[1] + t * ey;
    const double e2 = (p[0] - cx) * (p[0] - cx) + (p[1] - cy) * (p[1] - cy);
    if (e2 < d2) {
      d2 = e2;
      c[0] = cx;
      c[1] = cy;
    }
  }
  return d2;
}

inline bool inside_solid(const io::SolidSpec& s, int D, const double* p, const V3& d) {
  if (s.is_box) {
    for (int a = 0; a < D; ++a)
      if (!(p[a] - d[a] > s.box.min[a] && p[a] - d[a] < s.box.max[a])) return false;
    return true;
  }
  return inside_polygon(s.vertices, p[0] - d[0], p[1] - d[1]);
}

// Whether the solid at t = 0 excludes a fluid lattice point: inside it, or nearer its boundary
// than half a spacing (a fluid particle's own lattice cell would overlap the solid).
inline bool excludes_fluid(const io::SolidSpec& s, int D, const double* p, double dx) {
  const V3 d = initial_displacement(s.motion);
  const double margin = 0.5 * dx * (1 - 1e-6);
  const io::Box bb = bounds(s, D);
  for (int a = 0; a < D; ++a)
    if (p[a] - d[a] < bb.min[a] - margin || p[a] - d[a] > bb.max[a] + margin) return false;
  if (inside_solid(s, D, p, d)) return true;
  if (s.is_box) {
    double out2 = 0;  // distance from outside to the box
    for (int a = 0; a < D; ++a) {
      const double x = p[a] - d[a];
      const double e = x < s.box.min[a] ? s.box.min[a] - x : x > s.box.max[a] ? x - s.box.max[a] : 0.0;
      out2 += e * e;
    }
    return std::sqrt(out2) < margin;
  }
  const P2 q{p[0] - d[0], p[1] - d[1]};
  return nearest_polygon(s.vertices, q, 0).dist < margin;
}

}  // namespace sph::geom
