#include "accuracy.hpp"

#include <algorithm>
#include <cfenv>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <numeric>
#include <sstream>
#include <stdexcept>
#include <tuple>

namespace sph::service {
namespace {

using json = nlohmann::json;
using Vec = std::vector<double>;
using Mask = std::vector<bool>;
constexpr double nan_v = std::numeric_limits<double>::quiet_NaN();

std::string trim_ws(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t\r") - b + 1);
}

// float(cell) of Python, with "" as NaN: "nan", "inf", "1e-3" and so on.
double to_double(const std::string& cell) {
  const std::string s = trim_ws(cell);
  if (s.empty()) return nan_v;
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (end != s.c_str() + s.size()) throw std::runtime_error("not a number: \"" + s.substr(0, 40) + "\"");
  return v;
}

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  for (std::string cell; std::getline(ss, cell, ',');) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

// ------------------------------------------------------------ numpy's operations, as used there

double mean(const Vec& v) {
  if (v.empty()) return nan_v;
  return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

Vec pick(const Vec& v, const Mask& m) {
  Vec out;
  for (std::size_t i = 0; i < v.size(); ++i)
    if (m[i]) out.push_back(v[i]);
  return out;
}

bool any(const Mask& m) { return std::any_of(m.begin(), m.end(), [](bool b) { return b; }); }

Mask within(const Vec& t, double lo, double hi) {
  Mask m(t.size());
  for (std::size_t i = 0; i < t.size(); ++i) m[i] = t[i] >= lo && t[i] <= hi;
  return m;
}

// np.max: NaN when any value is NaN.
double max_of(const Vec& v) {
  double m = -std::numeric_limits<double>::infinity();
  for (double x : v) {
    if (std::isnan(x)) return nan_v;
    m = std::max(m, x);
  }
  return m;
}

// np.argmax of a boolean mask: the first true, 0 when none.
std::size_t first_true(const Mask& m) {
  for (std::size_t i = 0; i < m.size(); ++i)
    if (m[i]) return i;
  return 0;
}

// np.interp(x, xp, fp): linear, xp increasing, clamped to the end values outside.
double interp(double x, const Vec& xp, const Vec& fp) {
  const std::size_t n = xp.size();
  if (n == 0) return nan_v;
  if (std::isnan(x)) return nan_v;
  if (x <= xp[0]) return x < xp[0] ? fp[0] : fp[0];
  if (x >= xp[n - 1]) return fp[n - 1];
  // j with xp[j] <= x < xp[j + 1]
  const std::size_t j = static_cast<std::size_t>(std::upper_bound(xp.begin(), xp.end(), x) - xp.begin()) - 1;
  if (x == xp[j]) return fp[j];
  const double slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
  double r = slope * (x - xp[j]) + fp[j];
  if (std::isnan(r)) {  // numpy's fallback for infinite end values
    r = slope * (x - xp[j + 1]) + fp[j + 1];
    if (std::isnan(r) && fp[j] == fp[j + 1]) r = fp[j];
  }
  return r;
}

double median(Vec v) {
  if (v.empty()) return nan_v;
  for (double x : v)
    if (std::isnan(x)) return nan_v;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// metrics.running_mean: a centred running mean over `width` (odd number of samples, edges
// padded with the end values).
Vec running_mean(const Vec& t, const Vec& p, double width) {
  Vec d;
  for (std::size_t i = 1; i < t.size(); ++i) d.push_back(t[i] - t[i - 1]);
  const double dt = median(d);
  const double q = width / dt;
  if (!std::isfinite(q)) throw std::runtime_error("running mean: no time step between gauge rows");
  // Python's round(): half to even, as nearbyint in the default rounding mode.
  long w = std::max(1L, static_cast<long>(std::nearbyint(q)));
  if (w % 2 == 0) ++w;
  const std::size_t half = static_cast<std::size_t>(w / 2), n = p.size();
  Vec pad(n + 2 * half);
  for (std::size_t i = 0; i < pad.size(); ++i) {
    const std::size_t k = i < half ? 0 : std::min(n - 1, i - half);
    pad[i] = p[k];
  }
  const double kern = 1.0 / static_cast<double>(w);
  Vec out(n);
  for (std::size_t i = 0; i < n; ++i) {
    double s = 0;
    for (std::size_t k = 0; k < static_cast<std::size_t>(w); ++k) s += pad[i + k] * kern;
    out[i] = s;
  }
  return out;
}

Vec scaled(const Vec& v, double offset, double divisor) {
  Vec out(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) out[i] = (v[i] - offset) / divisor;
  return out;
}

json num(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

struct Column {
  json block;
  double a, H, g;
};

Column column_of(const json& c) {
  const json& b = c.at("fluid_blocks").at(0);
  Column col{b, 0, 0, 0};
  col.a = b.at("max").at(0).get<double>() - b.at("min").at(0).get<double>();
  col.H = b.at("max").at(1).get<double>() - b.at("min").at(1).get<double>();
  double g2 = 0;
  for (const auto& x : c.at("gravity")) g2 += x.get<double>() * x.get<double>();
  col.g = std::sqrt(g2);
  return col;
}

Vec ts_of(const Table& g, const Column& col) {
  const double s = std::sqrt(col.g / col.H);
  Vec ts = g.at("t");
  for (double& x : ts) x *= s;
  return ts;
}

// ------------------------------------------------------------ the metrics (metrics.py)

void front_metrics(const json& c, const Table& g, const References& refs, json& out) {
  if (!g.has("front") || g.rows == 0) return;
  const Column col = column_of(c);
  const Vec ts = ts_of(g, col);
  const double toe = col.block.at("max").at(0).get<double>();
  const Vec disp = scaled(g.at("front"), toe, col.H);
  const double to_wall = (c.at("tank").at("max").at(0).get<double>() - toe) / col.H;
  const Vec& rt = refs.martin_moyce.at("t_sqrt_g_over_H");
  const Vec& rx = refs.martin_moyce.at("x_over_H");
  Vec err;
  for (std::size_t i = 0; i < rt.size(); ++i) {
    if (rt[i] > ts.back()) break;
    const double dr = interp(rt[i], ts, disp);
    if (dr > to_wall - 0.05) break;
    err.push_back(dr - (rx[i] - 0.5));  // n^2 = 2: the toe starts at a = H/2
  }
  if (err.empty()) return;
  Vec sq(err.size());
  for (std::size_t i = 0; i < err.size(); ++i) sq[i] = err[i] * err[i];
  out["front_rms_H"] = num(std::sqrt(mean(sq)));
  out["front_lead_H"] = num(mean(err));
  out["front_points"] = err.size();
}

std::vector<std::string> pressure_gauges(const json& c) {
  std::vector<std::string> names;
  for (const auto& gg : c.value("gauges", json::array()))
    if (gg.value("kind", "") == "pressure") names.push_back(gg.at("name").get<std::string>());
  return names;
}

void pressure_metrics(const json& c, const Table& g, const References& refs, json& out) {
  const auto names = pressure_gauges(c);
  auto named = [&](const char* n) { return std::find(names.begin(), names.end(), n) != names.end() && g.has(n); };
  // Running means need a time step: a run's first gauge row alone has none (metrics.py would
  // raise there; the service answers what it can while a run starts).
  if (!named("p_wall_019H") || g.rows < 2) return;
  const bool has_high = named("p_wall_0267H");
  const Column col = column_of(c);
  const double rho = c.at("fluid").at("density").get<double>();
  const double unit = rho * col.g * col.H;
  const Vec ts = ts_of(g, col);
  const Vec p = scaled(g.at("p_wall_019H"), 0.0, unit);
  const Vec& bt = refs.buchner.at("t_sqrt_g_over_H");
  const Vec& bp = refs.buchner.at("p_over_rho_g_H");
  if (ts.back() >= 5.0) {
    const Mask win = within(ts, 3, 5);
    const Vec rm = running_mean(ts, p, 0.2);
    Vec dev(p.size());
    for (std::size_t i = 0; i < p.size(); ++i) dev[i] = p[i] - rm[i];
    const double plateau = mean(pick(p, win));
    const double buchner = mean(pick(bp, within(bt, 3, 5)));
    out["plateau"] = num(plateau);
    out["plateau_buchner"] = num(buchner);
    out["plateau_err"] = num(plateau - buchner);
    Vec d2 = pick(dev, win);
    for (double& x : d2) x *= x;
    out["noise"] = num(std::sqrt(mean(d2)));
    Vec hf = pick(dev, within(ts, 2, 6));
    for (double& x : hf) x *= x;
    out["hf_energy"] = num(mean(hf));
  }
  // The first impact on the low sensor against Buchner's experiment, on running means.
  const Vec sm = running_mean(ts, p, 0.1);
  const Mask iw = within(ts, 2, 3.5), bw = within(bt, 2, 3.5);
  Mask above(ts.size());
  bool any_above = false;
  for (std::size_t i = 0; i < ts.size(); ++i) {
    above[i] = iw[i] && sm[i] > 0.3;
    any_above = any_above || above[i];
  }
  if (any(iw) && any_above) {
    Mask b_above(bt.size());
    for (std::size_t i = 0; i < bt.size(); ++i) b_above[i] = bw[i] && bp[i] > 0.3;
    const double impact = ts[first_true(above)];
    out["impact_time"] = num(impact);
    out["impact_time_err"] = num(impact - bt[first_true(b_above)]);
    const double peak = max_of(pick(sm, iw));
    out["impact_peak"] = num(peak);
    out["impact_peak_err"] = num(peak - max_of(pick(bp, bw)));
  }
  Vec extremes = p;
  const Vec& mt = refs.marrone_p1.at("t_sqrt_g_over_H");
  const Vec& mp = refs.marrone_p1.at("p_H320");
  const Mask cw = within(mt, 2, std::min(6.0, ts.back()));
  auto rms_vs_marrone = [&](const Vec& smooth) {
    Vec sq;
    for (std::size_t i = 0; i < mt.size(); ++i)
      if (cw[i]) {
        const double e = interp(mt[i], ts, smooth) - mp[i];
        sq.push_back(e * e);
      }
    return std::sqrt(mean(sq));
  };
  if (any(cw)) out["p_rms_marrone_low"] = num(rms_vs_marrone(sm));
  if (has_high) {
    const Vec ph = scaled(g.at("p_wall_0267H"), 0.0, unit);
    extremes.insert(extremes.end(), ph.begin(), ph.end());
    if (any(cw)) out["p_rms_marrone"] = num(rms_vs_marrone(running_mean(ts, ph, 0.1)));
  }
  // np.nanmin / np.nanmax
  double lo = nan_v, hi = nan_v;
  for (double x : extremes) {
    if (std::isnan(x)) continue;
    lo = std::isnan(lo) ? x : std::min(lo, x);
    hi = std::isnan(hi) ? x : std::max(hi, x);
  }
  out["p_min"] = num(lo);
  out["p_max"] = num(hi);
}

void profile_metrics(const json& c, const Table& g, const References& refs, json& out) {
  if (g.rows < 2) return;  // as pressure_metrics: no running mean of one row
  const Column col = column_of(c);
  const double rho = c.at("fluid").at("density").get<double>();
  const double unit = rho * col.g * col.H;
  const double x_wall = c.at("tank").at("max").at(0).get<double>();
  std::vector<std::pair<double, std::string>> wall;  // (z/H, name), sorted as Python's tuples
  for (const auto& gg : c.value("gauges", json::array())) {
    if (gg.value("kind", "") != "pressure" || !gg.contains("position")) continue;
    const std::string name = gg.at("name").get<std::string>();
    if (std::abs(gg["position"].at(0).get<double>() - x_wall) < 1e-9 && name.rfind("p_wall_", 0) == 0 && g.has(name))
      wall.emplace_back(gg["position"].at(1).get<double>() / col.H, name);
  }
  std::sort(wall.begin(), wall.end());
  const Vec ts = ts_of(g, col);
  if (wall.size() >= 2 && ts.back() >= 5.0) {
    const Mask win = within(ts, 3, 5);
    json prof = json::array();
    std::vector<std::pair<double, double>> fit;
    for (const auto& [z, name] : wall) {
      const double v = mean(pick(g.at(name), win)) / unit;
      out["plateau_" + name.substr(7)] = num(v);
      prof.push_back({z, num(v)});
      if (z >= 0.01 - 1e-9 && z <= 0.267 + 1e-9) fit.emplace_back(z, v);
    }
    out["profile"] = prof;
    if (fit.size() >= 2) {  // minus the least-squares slope (np.polyfit, degree 1)
      double zm = 0, vm = 0;
      for (const auto& [z, v] : fit) zm += z, vm += v;
      zm /= static_cast<double>(fit.size());
      vm /= static_cast<double>(fit.size());
      double sxy = 0, sxx = 0;
      for (const auto& [z, v] : fit) sxy += (z - zm) * (v - vm), sxx += (z - zm) * (z - zm);
      out["profile_gradient"] = num(-(sxy / sxx));
    }
    if (out.contains("plateau_0267H") && out["plateau_0267H"].is_number()) {
      const Vec& mt = refs.marrone_p1.at("t_sqrt_g_over_H");
      const Vec& mp = refs.marrone_p1.at("p_H320");
      Vec at(401);
      const double step = 2.0 / 400.0;  // np.linspace(3, 5, 401)
      for (std::size_t i = 0; i < at.size(); ++i) at[i] = interp(i == 400 ? 5.0 : 3.0 + static_cast<double>(i) * step, mt, mp);
      out["plateau_0267H_err_marrone"] = num(out["plateau_0267H"].get<double>() - mean(at));
    }
  }
  if (!wall.empty()) {
    const Vec low = running_mean(ts, scaled(g.at(wall[0].second), 0.0, unit), 0.1);
    const Mask iw = within(ts, 2, 3.5);
    if (any(iw)) out["impact_peak_" + wall[0].second.substr(7)] = num(max_of(pick(low, iw)));
  }
  if (g.has("runup")) {
    const Vec r = scaled(g.at("runup"), 0.0, col.H);
    const Mask w26 = within(ts, 2, 6);
    Vec tf, rf;
    std::size_t k = 0;
    double best = -std::numeric_limits<double>::infinity();
    bool found = false;
    for (std::size_t i = 0; i < r.size(); ++i) {
      if (!std::isfinite(r[i])) continue;
      tf.push_back(ts[i]);
      rf.push_back(r[i]);
      if (w26[i] && (!found || r[i] > best)) best = r[i], k = i, found = true;
    }
    if (found) {
      out["runup_max"] = num(r[k]);
      out["runup_max_time"] = num(ts[k]);
      json ru = json::array();
      for (int i = 0; i < 8; ++i) {  // np.arange(2.5, 6.01, 0.5)
        const double t = 2.5 + i * 0.5;
        if (t <= ts.back()) ru.push_back({t, num(interp(t, tf, rf))});
      }
      out["runup"] = ru;
    }
  }
}

void still_water_metrics(const json& c, const Table& g, json& out) {
  if (!g.has("p_bottom") || !g.has("surface") || g.rows == 0) return;
  const json& b = c.at("fluid_blocks").at(0);
  const double h = b.at("max").at(1).get<double>() - b.at("min").at(1).get<double>();
  const Column col = column_of(c);
  const Vec& t = g.at("t");
  Mask end(t.size());
  for (std::size_t i = 0; i < t.size(); ++i) end[i] = t[i] >= 0.9 * t.back();
  const Mask early = within(t, 1, 2);
  if (!any(early)) return;
  const double p = mean(pick(g.at("p_bottom"), end)) / (c.at("fluid").at("density").get<double>() * col.g * h);
  const double drift = std::abs(mean(pick(g.at("surface"), end)) - mean(pick(g.at("surface"), early)));
  out["hydrostatic_err"] = num(std::abs(p - 1));
  out["surface_drift_dx"] = num(drift / c.at("particle_spacing").get<double>());
}

Table read_table_file(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + file.filename().string());
  std::stringstream ss;
  ss << in.rdbuf();
  try {
    return parse_csv(ss.str(), false);
  } catch (const std::exception& e) {
    throw std::runtime_error(file.filename().string() + ": " + e.what());
  }
}

}  // namespace

Table parse_csv(const std::string& text, bool drop_torn_tail) {
  Table t;
  std::size_t pos = 0;
  bool header = false;
  while (pos < text.size()) {
    const std::size_t nl = text.find('\n', pos);
    if (nl == std::string::npos && drop_torn_tail) break;  // a row still being written
    std::string line = text.substr(pos, nl == std::string::npos ? std::string::npos : nl - pos);
    pos = nl == std::string::npos ? text.size() : nl + 1;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (trim_ws(line).empty() || line[0] == '#') continue;
    auto cells = split(line);
    if (!header) {
      for (auto& c : cells) {
        c = trim_ws(c);
        if (c.empty() || t.columns.count(c)) throw std::runtime_error("bad header: empty or repeated column \"" + c + "\"");
        t.names.push_back(c);
        t.columns[c];
      }
      header = true;
      continue;
    }
    if (cells.size() != t.names.size())
      throw std::runtime_error("row " + std::to_string(t.rows + 1) + " has " + std::to_string(cells.size()) +
                               " cells, the header " + std::to_string(t.names.size()));
    for (std::size_t k = 0; k < cells.size(); ++k) t.columns[t.names[k]].push_back(to_double(cells[k]));
    ++t.rows;
  }
  return t;
}

const std::vector<std::string>& References::file_names() {
  static const std::vector<std::string> names = {"dambreak_front_martin_moyce_n2-2_table2.csv",
                                                 "dambreak_pressure_buchner2002_P1_pysph.csv",
                                                 "dambreak_pressure_marrone2011_deltaSPH_P1.csv",
                                                 "wedge_zhao1996_force_byeye.csv",
                                                 "wedge_zhao1996_velocity_byeye.csv"};
  return names;
}

References load_references(const std::filesystem::path& dir) {
  const auto& n = References::file_names();
  References r{read_table_file(dir / n[0]), read_table_file(dir / n[1]), read_table_file(dir / n[2]),
                read_table_file(dir / n[3]), read_table_file(dir / n[4])};
  const std::vector<std::tuple<const Table*, const char*, const char*>> need = {
      {&r.martin_moyce, "t_sqrt_g_over_H", n[0].c_str()}, {&r.martin_moyce, "x_over_H", n[0].c_str()},
      {&r.buchner, "t_sqrt_g_over_H", n[1].c_str()},      {&r.buchner, "p_over_rho_g_H", n[1].c_str()},
      {&r.marrone_p1, "t_sqrt_g_over_H", n[2].c_str()},   {&r.marrone_p1, "p_H320", n[2].c_str()},
      {&r.wedge_force, "t_s", n[3].c_str()},              {&r.wedge_force, "F_meas_N", n[3].c_str()},
      {&r.wedge_velocity, "t_s", n[4].c_str()},           {&r.wedge_velocity, "V_meas_m_s", n[4].c_str()}};
  for (const auto& [table, column, file] : need)
    if (!table->has(column)) throw std::runtime_error(std::string(file) + ": no column " + column);
  return r;
}

std::filesystem::path reference_dir() {
  if (const char* env = std::getenv("SPH_SERVICE_REFERENCE_DIR"); env && *env) return env;
  return SPH_SERVICE_REFERENCE_DIR;
}

// [[x_i, y_i], ...]: every k-th row and the last, at most max_points (see accuracy.hpp).
json decimated(const Vec& x, const Vec& y, std::size_t max_points) {
  json run = json::array();
  const std::size_t n = x.size();
  if (n == 0) return run;
  const std::size_t stride = n <= max_points ? 1
                             : max_points <= 2 ? std::max<std::size_t>(1, n - 1)
                                               : (n - 1 + max_points - 3) / (max_points - 2);
  for (std::size_t i = 0; i < n; i += stride) run.push_back({num(x[i]), num(y[i])});
  if ((n - 1) % stride != 0) run.push_back({num(x[n - 1]), num(y[n - 1])});
  return run;
}

json points(const Vec& x, const Vec& y, double y_scale) {
  json out = json::array();
  for (std::size_t i = 0; i < x.size() && i < y.size(); ++i) out.push_back({num(x[i]), num(y[i] * y_scale)});
  return out;
}

json accuracy_curves(const json& c, const Table& g, const References& refs, std::size_t max_points) {
  json out = json::array();
  if (!g.has("t") || g.rows == 0) return out;
  // The falling wedge (wedge_entry*): each free body's downward velocity and vertical force
  // against Zhao, Faltinsen & Aarsnes (1996), t = 0 at keel contact in both.
  if (c.value("name", "").rfind("wedge_entry", 0) == 0)
    for (const auto& solid : c.value("solids", json::array())) {
      if (!solid.contains("motion") || solid["motion"].value("kind", "") != "free") continue;
      const std::string S = solid.value("name", "");
      if (!g.has(S + "_v") || !g.has(S + "_fy")) continue;
      Vec down = g.at(S + "_v");
      for (double& v : down) v = -v;
      constexpr double section = 0.2;  // m: the rig's force-measuring section
      out.push_back({{"name", S + "_velocity"}, {"x", "t (s)"}, {"y", "downward velocity (m/s)"},
                     {"scale", json::object()}, {"run", decimated(g.at("t"), down, max_points)},
                     {"reference", {{"label", "Zhao, Faltinsen & Aarsnes (1996), measured (by eye, ±0.05 m/s)"},
                                    {"file", References::file_names()[4]},
                                    {"points", points(refs.wedge_velocity.at("t_s"), refs.wedge_velocity.at("V_meas_m_s"), 1.0)}}}});
      out.push_back({{"name", S + "_force"}, {"x", "t (s)"}, {"y", "vertical force (N/m)"},
                     {"scale", {{"section_m", section}}}, {"run", decimated(g.at("t"), g.at(S + "_fy"), max_points)},
                     {"reference", {{"label", "Zhao, Faltinsen & Aarsnes (1996), measured on the 0.2 m section ÷ 0.2 m (by eye, ±1,250 N/m)"},
                                    {"file", References::file_names()[3]},
                                    {"points", points(refs.wedge_force.at("t_s"), refs.wedge_force.at("F_meas_N"), 1.0 / section)}}}});
    }
  const auto gauges = c.value("gauges", json::array());
  const bool front = std::any_of(gauges.begin(), gauges.end(), [](const json& gg) { return gg.value("kind", "") == "front"; });
  if (front && g.has("front")) {
    // front_metrics' scaling: the distance run from the toe, d/H, against t √(g/H).
    const Column col = column_of(c);
    const Vec ts = ts_of(g, col);
    const Vec disp = scaled(g.at("front"), col.block.at("max").at(0).get<double>(), col.H);
    json run = decimated(ts, disp, max_points), ref = json::array();
    const Vec& rt = refs.martin_moyce.at("t_sqrt_g_over_H");
    const Vec& rx = refs.martin_moyce.at("x_over_H");
    for (std::size_t i = 0; i < rt.size(); ++i) ref.push_back({num(rt[i]), num(rx[i] - 0.5)});
    out.push_back({{"name", "front"},
                   {"x", "t √(g/H)"},
                   {"y", "d/H"},
                   {"scale", {{"H", col.H}, {"g", col.g}}},
                   {"run", std::move(run)},
                   {"reference", {{"label", "Martin & Moyce (1952), n² = 2"}, {"file", References::file_names()[0]},
                                  {"points", std::move(ref)}}}});
  }
  return out;
}

json accuracy_metrics(const json& c, const Table& g, const References& refs) {
  json out = json::object();
  if (!g.has("t")) return out;
  const auto gauges = c.value("gauges", json::array());
  const bool front = std::any_of(gauges.begin(), gauges.end(), [](const json& gg) { return gg.value("kind", "") == "front"; });
  if (front) front_metrics(c, g, refs, out);
  pressure_metrics(c, g, refs, out);
  profile_metrics(c, g, refs, out);
  still_water_metrics(c, g, out);
  return out;
}

}  // namespace sph::service
