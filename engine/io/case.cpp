// Case files: one walk over the document both validates and resolves it (see read_case), so the
// validator and the parser can never disagree about what a key means or what its default is.
// The contract is written down in schemas/case.schema.json; keep the two in step.
#include "io/case.hpp"
#include "io/text.hpp"  // exact_double: numbers in the messages

#include "physics/solid_geometry.hpp"  // pure geometry (header-only): polygon checks

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <initializer_list>
#include <iterator>
#include <limits>
#include <set>
#include <string_view>
#include <utility>

namespace sph::io {

namespace {

using Vec = std::array<double, 3>;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kGravity = 9.81;  // m/s^2, default |g|

// ---------------------------------------------------------------------------------------------
// Text helpers


// A JSON string literal; bytes that are not UTF-8 (a --set VALUE is raw argv) become U+FFFD
// instead of throwing type_error 316 out of the validator.
std::string in_quotes(std::string_view s) {
  return json(std::string(s)).dump(-1, ' ', false, json::error_handler_t::replace);
}

// `s` with every byte that is not UTF-8 replaced by U+FFFD: nlohmann's parse errors quote the
// last bytes read, which can end inside a character, and a problem must be sendable as JSON.
std::string utf8_or_replaced(const std::string& s) {
  return json::parse(json(s).dump(-1, ' ', false, json::error_handler_t::replace)).get<std::string>();
}

// RFC 6901 escaping of one reference token.
std::string pointer_token(std::string_view key) {
  std::string out;
  for (const char c : key) {
    if (c == '~') out += "~0";
    else if (c == '/') out += "~1";
    else out += c;
  }
  return out;
}

std::string child_path(const std::string& parent, std::string_view key) {
  return parent + "/" + pointer_token(key);
}
std::string child_path(const std::string& parent, std::size_t index) {
  return parent + "/" + std::to_string(index);
}

// What a value is, for "got ..." in messages: the type, and the value itself when it is short.
std::string describe(const json& v) {
  switch (v.type()) {
    case json::value_t::null: return "null";
    case json::value_t::boolean: return std::string("boolean ") + (v.get<bool>() ? "true" : "false");
    case json::value_t::string: {
      const auto& s = v.get_ref<const std::string&>();
      return "string " + (s.size() <= 40 ? in_quotes(s) : in_quotes(s.substr(0, 37) + "..."));
    }
    case json::value_t::object: return "an object";
    case json::value_t::array: return "an array of " + std::to_string(v.size()) + " entries";
    default: return "number " + v.dump();
  }
}

// Optimal-string-alignment distance (Levenshtein plus adjacent transpositions), for "did you mean".
std::size_t edit_distance(std::string_view a, std::string_view b) {
  std::vector<std::vector<std::size_t>> d(a.size() + 1, std::vector<std::size_t>(b.size() + 1));
  for (std::size_t i = 0; i <= a.size(); ++i) d[i][0] = i;
  for (std::size_t j = 0; j <= b.size(); ++j) d[0][j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t cost = a[i - 1] == b[j - 1] ? 0 : 1;
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1])
        d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
    }
  }
  return d[a.size()][b.size()];
}

// ---------------------------------------------------------------------------------------------
// Ranges

// An interval of allowed values; `text()` is how messages state it ("> 0", "in (0, 1]").
struct Range {
  double lo = -kInf, hi = kInf;
  bool lo_closed = true, hi_closed = true;

  bool contains(double v) const {
    return (lo_closed ? v >= lo : v > lo) && (hi_closed ? v <= hi : v < hi);
  }
  std::string text() const {
    if (hi == kInf) return lo == -kInf ? "" : (lo_closed ? ">= " : "> ") + exact_double(lo);
    if (lo == -kInf) return (hi_closed ? "<= " : "< ") + exact_double(hi);
    return std::string("in ") + (lo_closed ? "[" : "(") + exact_double(lo) + ", " + exact_double(hi) +
           (hi_closed ? "]" : ")");
  }
};

constexpr Range kAny{};
constexpr Range kPositive{0, kInf, false, true};
constexpr Range kNonNegative{0, kInf, true, true};
constexpr Range kUnit{0, 1, true, true};             // [0, 1]
constexpr Range kPositiveUnit{0, 1, false, true};    // (0, 1]
constexpr Range at_least(double lo) { return {lo, kInf, true, true}; }
constexpr Range closed(double lo, double hi) { return {lo, hi, true, true}; }

// "a number > 0", "an integer in [2, 3]", "a number"
std::string noun_with_range(std::string_view noun, const Range& range) {
  const std::string r = range.text();
  return std::string(noun) + (r.empty() ? "" : " " + r);
}

// ---------------------------------------------------------------------------------------------
// The reader: collects problems and checks single values

// One looked-up key: its value (nullptr when absent) and where it lives.
struct Field {
  const json* value = nullptr;
  std::string path;
  bool required = false;  // absent and required: the check that receives it reports "missing"
};

// Owns the problem list and the typed checks. Every check returns nullopt after reporting a
// problem (or silently for an absent optional field), so callers chain checks without branching
// on errors, and cross-field rules run only on values that passed their own checks.
class Reader {
 public:
  std::vector<CaseProblem> problems;

  void fail(std::string path, std::string message) {
    problems.push_back({std::move(path), std::move(message)});
  }

  // True when the field holds a value; reports a missing required field as `expected`.
  bool present(const Field& f, std::string_view expected) {
    if (f.value) return true;
    if (f.required) {
      const auto slash = f.path.rfind('/');
      fail(f.path, "missing required key " + in_quotes(f.path.substr(slash + 1)) + " (expected " +
                       std::string(expected) + ")");
    }
    return false;
  }

  // Both return nullopt so that a check can `return reject(...)`.
  std::nullopt_t reject(const std::string& path, std::string message) {
    fail(path, std::move(message));
    return std::nullopt;
  }
  std::nullopt_t wrong_type(const Field& f, std::string_view expected) {
    return reject(f.path, "expected " + std::string(expected) + ", got " + describe(*f.value));
  }

  std::optional<double> number(const Field& f, const Range& range = kAny) {
    const std::string expected = noun_with_range("a number", range);
    if (!present(f, expected)) return {};
    if (!f.value->is_number()) return wrong_type(f, expected);
    const double v = f.value->get<double>();
    if (!std::isfinite(v)) return reject(f.path, "expected a finite number, got " + f.value->dump());
    if (!range.contains(v)) return reject(f.path, "expected " + expected + ", got " + exact_double(v));
    return v;
  }

  // JSON Schema's notion of an integer: any number with no fractional part (2.0 is fine, 2.5 not).
  std::optional<int> integer(const Field& f, const Range& range) {
    const std::string expected = noun_with_range("an integer", range);
    if (!present(f, expected)) return {};
    if (!f.value->is_number()) return wrong_type(f, expected);
    const double v = f.value->get<double>();
    if (!std::isfinite(v) || v != std::floor(v) || !range.contains(v))
      return reject(f.path, "expected " + expected + ", got " + f.value->dump());
    // Ranges may be open above; this cap is what keeps the cast to int defined.
    if (std::abs(v) > 1e9) return reject(f.path, "expected " + expected + " of at most 1e9, got " + f.value->dump());
    return static_cast<int>(v);
  }

  std::optional<bool> boolean(const Field& f) {
    if (!present(f, "a boolean")) return {};
    if (!f.value->is_boolean()) return wrong_type(f, "a boolean (true or false)");
    return f.value->get<bool>();
  }

  std::optional<std::string> string(const Field& f) {
    if (!present(f, "a string")) return {};
    if (!f.value->is_string()) return wrong_type(f, "a string");
    return f.value->get<std::string>();
  }

  std::optional<std::string> choice(const Field& f, std::initializer_list<std::string_view> options) {
    std::string expected = "one of ";
    for (const auto o : options) expected += (o == *options.begin() ? "" : ", ") + in_quotes(o);
    if (!present(f, expected)) return {};
    if (!f.value->is_string()) return wrong_type(f, expected);
    const auto& s = f.value->get_ref<const std::string&>();
    if (std::find(options.begin(), options.end(), s) == options.end())
      return reject(f.path, "expected " + expected + ", got " + in_quotes(s));
    return s;
  }

  // An array of exactly `size` numbers (unused components stay 0). With no size known (the
  // dimension itself was invalid) the entries are still checked, but nothing is returned.
  std::optional<Vec> vector(const Field& f, std::optional<int> size, const Range& range = kAny) {
    const std::string expected =
        size ? "an array of " + std::to_string(*size) + " numbers" : std::string("an array of numbers");
    if (!present(f, expected)) return {};
    if (!f.value->is_array() || (size && f.value->size() != static_cast<std::size_t>(*size)))
      return wrong_type(f, expected);
    bool ok = size.has_value();
    Vec out{0, 0, 0};
    for (std::size_t i = 0; i < f.value->size(); ++i) {
      const auto v = number({&(*f.value)[i], child_path(f.path, i), true}, range);
      if (!v) ok = false;
      else if (i < 3) out[i] = *v;
    }
    return ok ? std::optional<Vec>(out) : std::nullopt;
  }

  const json* array(const Field& f, std::string_view expected) {
    if (!present(f, expected)) return nullptr;
    if (f.value->is_array()) return f.value;
    wrong_type(f, expected);
    return nullptr;
  }
};

// ---------------------------------------------------------------------------------------------
// Reading one object

// A JSON object being read. It remembers which keys were asked for, and on destruction reports
// every other key as unknown: a key is accepted only because some code reads it, so a misspelt
// key can never be ignored and fall back to a default. It also mirrors defaults into the
// resolved document (`out`), which starts as a copy of the input.
class ObjectReader {
 public:
  // `what` names the object for a type error, e.g. "an object {\"min\", \"max\"}".
  ObjectReader(Reader& r, const Field& f, json* out, std::string_view what)
      : r_(r), path_(f.path), first_problem_(r.problems.size()) {
    if (!r.present(f, what)) return;
    if (!f.value->is_object()) {
      r.wrong_type(f, what);
      return;
    }
    in_ = f.value;
    out_ = out;
  }
  ObjectReader(const ObjectReader&) = delete;
  ObjectReader& operator=(const ObjectReader&) = delete;

  ~ObjectReader() { report_unknown_keys(); }

  const std::string& path() const { return path_; }

  Field optional(std::string_view key) { return lookup(key, false); }
  Field required(std::string_view key) { return lookup(key, true); }

  // Absent: the default is written into the resolved document and checked like a given value.
  Field defaulted(std::string_view key, json fallback) {
    Field f = lookup(key, false);
    if (in_ && !f.value) {
      auto& slot = out_ ? (*out_)[std::string(key)] : scratch_;
      slot = std::move(fallback);
      f.value = &slot;
    }
    return f;
  }

  // A nested object. An absent optional one reads as {} so that its defaults get filled in.
  ObjectReader object(std::string_view key, bool required, std::string_view what) {
    Field f = lookup(key, required);
    json* child_out = resolved(key);
    if (in_ && !f.value && !required) {
      static const json empty = json::object();
      f.value = &empty;
      if (out_) child_out = &((*out_)[std::string(key)] = json::object());
    }
    return ObjectReader(r_, f, child_out, what);
  }

  // The resolved copy of `key`, to write derived values into (nullptr if there is none).
  json* resolved(std::string_view key) {
    if (!out_) return nullptr;
    const auto it = out_->find(key);
    return it == out_->end() ? nullptr : &*it;
  }

  void put(std::string_view key, json value) {
    if (out_) (*out_)[std::string(key)] = std::move(value);
  }

  // Accept whatever else is there: used once the object is known to be wrong as a whole (a gauge
  // of unknown kind), where "unknown key" reports would only be noise.
  void accept_remaining_keys() {
    if (in_)
      for (const auto& [key, value] : in_->items()) read_.insert(key);
  }

  // Words that place an unknown key, e.g. "for a \"pressure\" gauge": allowed keys depend on the kind.
  void set_unknown_key_context(std::string context) { unknown_context_ = std::move(context); }

 private:
  Field lookup(std::string_view key, bool required) {
    read_.insert(std::string(key));
    Field f{nullptr, child_path(path_, key), required && in_ != nullptr};
    if (in_) {
      const auto it = in_->find(key);
      if (it != in_->end()) f.value = &*it;
    }
    return f;
  }

  void report_unknown_keys() {
    if (!in_) return;
    std::vector<CaseProblem> unknown;
    for (const auto& [key, value] : in_->items()) {
      if (read_.count(key)) continue;
      std::string message = "unknown key " + in_quotes(key);
      if (!unknown_context_.empty()) message += " " + unknown_context_;
      message += " (" + suggestion(key) + ")";
      unknown.push_back({child_path(path_, key), std::move(message)});
    }
    // Placed before the problems found inside this object: a misspelt key is usually the cause of
    // a "missing required key" reported for the same object, so it should be read first.
    r_.problems.insert(r_.problems.begin() + static_cast<std::ptrdiff_t>(first_problem_), unknown.begin(),
                       unknown.end());
  }

  std::string suggestion(const std::string& key) const {
    const std::size_t limit = key.size() <= 4 ? 1 : 2;
    const std::string* best = nullptr;
    std::size_t best_distance = limit + 1;
    for (const auto& known : read_) {
      const std::size_t d = edit_distance(key, known);
      if (d < best_distance) best = &known, best_distance = d;
    }
    if (best) return "did you mean " + in_quotes(*best) + "?";
    std::string allowed = "allowed: ";
    for (const auto& known : read_) allowed += (known == *read_.begin() ? "" : ", ") + known;
    return allowed;
  }

  Reader& r_;
  std::string path_;
  std::size_t first_problem_;
  const json* in_ = nullptr;  // nullptr: absent or not an object (already reported)
  json* out_ = nullptr;
  json scratch_;              // holds a default when there is no resolved document to hold it
  std::set<std::string> read_;
  std::string unknown_context_;
};

// ---------------------------------------------------------------------------------------------
// The sections of a case

// Values that later sections check against; each is empty when it was itself invalid.
struct Geometry {
  std::optional<int> dimension;
  std::optional<Vec> gravity;
  std::optional<double> spacing;
  std::optional<Box> tank;
};

const char* const kAxisNames[] = {"x", "y", "z"};

std::optional<Box> read_tank(Reader& r, ObjectReader& root, const Geometry& g, CaseConfig& cfg) {
  ObjectReader tank = root.object("tank", true, "an object {\"min\", \"max\", \"open_top\"}");
  const auto min = r.vector(tank.required("min"), g.dimension);
  const auto max = r.vector(tank.required("max"), g.dimension);
  if (const auto open = r.boolean(tank.defaulted("open_top", false))) cfg.open_top = *open;
  if (!min || !max) return {};

  bool ok = true;
  for (int i = 0; i < *g.dimension; ++i) {
    if ((*max)[i] > (*min)[i]) continue;
    r.fail(child_path(tank.path() + "/max", i), "expected a number > tank min[" + std::to_string(i) + "] = " +
                                                    exact_double((*min)[i]) + ", got " +
                                                    exact_double((*max)[i]));
    ok = false;
  }
  if (!ok) return {};
  cfg.tank = Box{*min, *max};
  return cfg.tank;
}

// Every tank extent must hold at least 4 particle spacings, or there is no interior to speak of.
void check_spacing_fits_tank(Reader& r, const Geometry& g) {
  if (!g.spacing || !g.tank) return;
  int thinnest = 0;
  for (int i = 1; i < *g.dimension; ++i)
    if (g.tank->max[i] - g.tank->min[i] < g.tank->max[thinnest] - g.tank->min[thinnest]) thinnest = i;
  const double extent = g.tank->max[thinnest] - g.tank->min[thinnest];
  if (extent >= 4 * *g.spacing) return;
  r.fail("/particle_spacing", "spacing too coarse for the tank: expected at most 1/4 of every tank extent (the tank is " +
                                  exact_double(extent) + " m along " + kAxisNames[thinnest] +
                                  ", so at most " + exact_double(extent / 4) + "), got " +
                                  exact_double(*g.spacing));
}

void read_fluid_blocks(Reader& r, ObjectReader& root, const Geometry& g, CaseConfig& cfg) {
  const Field field = root.required("fluid_blocks");
  const json* blocks = r.array(field, "a non-empty array of {\"min\", \"max\"} blocks");
  if (!blocks) return;
  if (blocks->empty()) {
    r.fail(field.path, "expected a non-empty array of {\"min\", \"max\"} blocks, got an empty array");
    return;
  }
  json* out = root.resolved("fluid_blocks");
  std::vector<std::optional<Box>> checked;
  for (std::size_t b = 0; b < blocks->size(); ++b) {
    const std::string path = child_path(field.path, b);
    ObjectReader block(r, {&(*blocks)[b], path, true}, out ? &(*out)[b] : nullptr,
                       "an object {\"min\", \"max\"}");
    const auto min = r.vector(block.required("min"), g.dimension);
    const auto max = r.vector(block.required("max"), g.dimension);
    checked.emplace_back();
    if (!min || !max) continue;

    bool ok = true;
    for (int i = 0; i < *g.dimension; ++i) {
      const std::string axis = std::to_string(i);
      if (g.tank && (*min)[i] < g.tank->min[i]) {
        r.fail(path + "/min/" + axis, "expected a number >= tank min[" + axis + "] = " +
                                          exact_double(g.tank->min[i]) + " (blocks lie inside the tank), got " +
                                          exact_double((*min)[i]));
        ok = false;
      }
      if (g.tank && (*max)[i] > g.tank->max[i]) {
        r.fail(path + "/max/" + axis, "expected a number <= tank max[" + axis + "] = " +
                                          exact_double(g.tank->max[i]) + " (blocks lie inside the tank), got " +
                                          exact_double((*max)[i]));
        ok = false;
      }
      const double thickness = (*max)[i] - (*min)[i];
      if (thickness <= 0) {
        r.fail(path + "/max/" + axis, "expected a number > min[" + axis + "] = " + exact_double((*min)[i]) +
                                          ", got " + exact_double((*max)[i]));
        ok = false;
      } else if (g.spacing && thickness < *g.spacing) {
        r.fail(path + "/max/" + axis, "block is thinner than particle_spacing (" + exact_double(*g.spacing) +
                                          ") along " + kAxisNames[i] + ": expected max - min >= " +
                                          exact_double(*g.spacing) + ", got " + exact_double(thickness));
        ok = false;
      }
    }
    if (!ok) continue;
    const Box box{*min, *max};
    checked.back() = box;
    cfg.fluid_blocks.push_back(box);

    // Touching faces are fine (particles sit at lattice cell centres); sharing volume is not.
    for (std::size_t other = 0; other < b; ++other) {
      if (!checked[other]) continue;
      bool overlap = true;
      for (int i = 0; i < *g.dimension; ++i)
        overlap = overlap && box.min[i] < checked[other]->max[i] && checked[other]->min[i] < box.max[i];
      if (overlap)
        r.fail(path, "fluid blocks must not overlap: this block overlaps " + child_path(field.path, other));
    }
  }
}

// sound_speed: a number (m/s), or {"factor": k, "reference_height": H} meaning k * sqrt(|g| H),
// the usual weakly-compressible choice of k times the largest expected flow speed sqrt(g H).
void read_fluid(Reader& r, ObjectReader& root, const Geometry& g, CaseConfig& cfg) {
  ObjectReader fluid = root.object("fluid", true, "an object {\"density\", \"sound_speed\"}");
  if (const auto rho = r.number(fluid.defaulted("density", 1000.0), kPositive)) cfg.density = *rho;

  const char* const expected = "a number > 0 (m/s) or an object {\"factor\", \"reference_height\"}";
  const Field sound = fluid.required("sound_speed");
  std::optional<double> c;
  if (sound.value && sound.value->is_object()) {
    ObjectReader form = fluid.object("sound_speed", true, expected);
    const auto k = r.number(form.required("factor"), kPositive);
    const auto h = r.number(form.required("reference_height"), kPositive);
    if (k && h && g.gravity) {
      const Vec& gv = *g.gravity;
      const double g_abs = std::sqrt(gv[0] * gv[0] + gv[1] * gv[1] + gv[2] * gv[2]);
      c = *k * std::sqrt(g_abs * *h);
      if (!(*c > 0)) {
        r.fail(sound.path, "the factor form gives 0 m/s because gravity is zero; give sound_speed as a number");
        c.reset();
      }
    }
  } else if (r.present(sound, expected)) {
    if (sound.value->is_number()) c = r.number(sound, kPositive);
    else r.wrong_type(sound, expected);
  }

  // sound_speed_mps is what the engine writes into the resolved case; accepting it back (when it
  // agrees) lets a resolved case be run again as it is.
  const Field written = fluid.optional("sound_speed_mps");
  if (const auto given = r.number(written, kPositive); given && c && std::abs(*given - *c) > 1e-12 * *c)
    r.fail(written.path, "sound_speed_mps is written by the engine and must equal the resolved sound_speed (" +
                             exact_double(*c) + ") or be left out, got " + exact_double(*given));
  if (c) {
    cfg.sound_speed = *c;
    fluid.put("sound_speed_mps", *c);
  }
}

void read_time(Reader& r, ObjectReader& root, CaseConfig& cfg) {
  ObjectReader time = root.object("time", true, "an object {\"end\", \"dt\", \"cfl\"}");
  if (const auto end = r.number(time.required("end"), kPositive)) cfg.time_end = *end;

  const Field dt = time.defaulted("dt", "auto");
  if (dt.value && dt.value->is_number()) {
    cfg.dt_fixed = r.number(dt, kPositive);
  } else if (dt.value && *dt.value != "auto") {
    r.wrong_type(dt, "\"auto\" or a number > 0");
  }
  if (const auto cfl = r.number(time.defaulted("cfl", 0.2), kPositiveUnit)) cfg.cfl = *cfl;
}

void read_physics(Reader& r, ObjectReader& root, CaseConfig& cfg) {
  ObjectReader physics = root.object("physics", false, "an object");
  if (auto v = r.choice(physics.defaulted("kernel", "wendland_c2"), {"wendland_c2", "cubic_spline"})) cfg.kernel = *v;
  if (auto v = r.number(physics.defaulted("smoothing_ratio", 1.5), closed(1, 3))) cfg.smoothing_ratio = *v;
  if (auto v = r.number(physics.defaulted("alpha", 0.01), kUnit)) cfg.alpha = *v;
  if (auto v = r.number(physics.defaulted("delta_sph", 0.1), kUnit)) cfg.delta_sph = *v;
  if (auto v = r.boolean(physics.defaulted("shifting", true))) cfg.shifting = *v;
  if (auto v = r.choice(physics.defaulted("wall", "free_slip"), {"free_slip", "no_slip"})) cfg.wall = *v;
  if (auto v = r.number(physics.defaulted("wall_contact", 0.1), closed(0, 0.25))) cfg.wall_contact = *v;
}

void read_output(Reader& r, ObjectReader& root, CaseConfig& cfg) {
  ObjectReader output = root.object("output", false, "an object");
  if (auto v = r.number(output.defaulted("snapshot_interval", 0.1), kNonNegative)) cfg.snapshot_interval = *v;
  if (auto v = r.number(output.defaulted("gauge_interval", 0.01), kPositive)) cfg.gauge_interval = *v;
  if (auto v = r.number(output.defaulted("checkpoint_interval", 0), kNonNegative)) cfg.checkpoint_interval = *v;
}

bool is_gauge_name(const std::string& name) {
  return !name.empty() && std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
           c == '-';
  });
}

// A coordinate of a gauge must lie in the tank box (faces included).
void check_in_tank(Reader& r, const std::string& path, double v, const Geometry& g, int axis) {
  if (!g.tank) return;
  const Range inside = closed(g.tank->min[axis], g.tank->max[axis]);
  if (!inside.contains(v))
    r.fail(path, std::string("expected a number ") + inside.text() + " (inside the tank along " + kAxisNames[axis] +
                     "), got " + exact_double(v));
}

void read_gauges(Reader& r, ObjectReader& root, const Geometry& g, CaseConfig& cfg) {
  const Field field = root.optional("gauges");
  const json* gauges = r.array(field, "an array of gauges");
  if (!gauges) return;
  json* out = root.resolved("gauges");
  std::vector<std::pair<std::string, std::string>> names;  // (name, path of the gauge holding it)

  for (std::size_t i = 0; i < gauges->size(); ++i) {
    const std::string path = child_path(field.path, i);
    ObjectReader gauge(r, {&(*gauges)[i], path, true}, out ? &(*out)[i] : nullptr,
                       "an object {\"name\", \"kind\", ...}");
    GaugeSpec spec;
    const Field name_field = gauge.required("name");
    if (const auto name = r.string(name_field)) {
      spec.name = *name;
      const auto same = std::find_if(names.begin(), names.end(), [&](const auto& n) { return n.first == *name; });
      if (!is_gauge_name(*name))
        r.fail(name_field.path, "expected a non-empty name of letters, digits, '_', '.' or '-', got " + in_quotes(*name));
      else if (same != names.end())
        r.fail(name_field.path, "duplicate gauge name " + in_quotes(*name) + " (also at " + same->second + ")");
      else
        names.emplace_back(*name, path);
    }

    const auto kind = r.choice(gauge.required("kind"), {"front", "pressure", "elevation", "kinetic_energy"});
    if (!kind) {
      gauge.accept_remaining_keys();
      continue;
    }
    if (!g.dimension) {  // the kind's keys are dimension-dependent; the dimension is already reported
      gauge.accept_remaining_keys();
      continue;
    }
    const int dim = *g.dimension;
    spec.kind = *kind;
    gauge.set_unknown_key_context("for a " + in_quotes(*kind) + " gauge");
    bool ok = true;
    if (*kind == "front") {
      const auto axis = r.integer(gauge.defaulted("axis", 0), closed(0, dim - 1));
      ok = axis.has_value();
      spec.axis = axis.value_or(0);
    } else if (*kind == "pressure") {
      const Field position = gauge.required("position");
      const auto p = r.vector(position, g.dimension);
      ok = p.has_value();
      if (p) {
        spec.position = *p;
        for (int a = 0; a < dim; ++a) check_in_tank(r, child_path(position.path, a), (*p)[a], g, a);
      }
    } else if (*kind == "elevation") {
      // A vertical line: at x in 2D, at (x, z) in 3D; y is vertical in both.
      const Field x = gauge.required("x");
      if (dim == 2) {
        const auto v = r.number(x);
        ok = v.has_value();
        if (v) {
          spec.x = {*v, 0};
          check_in_tank(r, x.path, *v, g, 0);
        }
      } else {
        const auto v = r.vector(x, 2);
        ok = v.has_value();
        if (v) {
          spec.x = {(*v)[0], (*v)[1]};
          check_in_tank(r, x.path + "/0", (*v)[0], g, 0);
          check_in_tank(r, x.path + "/1", (*v)[1], g, 2);
        }
      }
    }
    if (ok) cfg.gauges.push_back(spec);
  }
}

// ---------------------------------------------------------------------------------------------
// Solids, the sponge and the dam-break gate (issue 13)

// A free rigid body (issue 14): mass, inertia, initial velocity and omega, and the degrees of
// freedom held fixed ("constraints": an array of distinct names from "x", "y", "theta" in 2D;
// "x", "y", "z" in 3D, where a free body translates only). The inertia is required only where
// the rotation is free.
void read_free_motion(Reader& r, ObjectReader& motion, const Geometry& g, SolidMotion& m) {
  const int dim = g.dimension.value_or(2);
  if (auto v = r.number(motion.required("mass"), kPositive)) m.mass = *v;
  const Field cf = motion.defaulted("constraints", json::array());
  std::vector<std::string_view> names{"x", "y"};
  names.push_back(dim == 3 ? "z" : "theta");
  if (const json* c = r.array(cf, dim == 3 ? "an array of the fixed degrees of freedom from \"x\", \"y\", \"z\""
                                           : "an array of the fixed degrees of freedom from \"x\", \"y\", \"theta\"")) {
    for (std::size_t i = 0; i < c->size(); ++i) {
      const Field e{&(*c)[i], child_path(cf.path, i), true};
      const auto name = dim == 3 ? r.choice(e, {"x", "y", "z"}) : r.choice(e, {"x", "y", "theta"});
      if (!name) continue;
      bool* slot = *name == "theta" ? &m.fixed_rotation : &m.fixed_axis[*name == "x" ? 0 : *name == "y" ? 1 : 2];
      if (*slot) r.fail(e.path, "degree of freedom " + in_quotes(*name) + " is listed twice");
      *slot = true;
    }
  }
  if (dim == 3) m.fixed_rotation = true;  // 3D free bodies translate only (README)
  const Field inf = m.fixed_rotation ? motion.optional("inertia") : motion.required("inertia");
  if (inf.value || inf.required)
    if (auto v = r.number(inf, kPositive)) m.inertia = *v;
  if (auto v = r.vector(motion.defaulted("velocity", dim == 3 ? json{0, 0, 0} : json{0, 0}), dim)) m.velocity = *v;
  const Field of = motion.defaulted("omega", 0.0);
  if (auto v = r.number(of)) {
    m.omega = *v;
    if (m.omega != 0 && m.fixed_rotation)
      r.fail(of.path, dim == 3 ? std::string("expected 0 (a 3D free body translates only), got ") + exact_double(*v)
                               : "expected 0 (\"theta\" is constrained), got " + exact_double(*v));
  }
  for (int a = 0; a < dim; ++a)
    if (m.fixed_axis[static_cast<std::size_t>(a)] && m.velocity[static_cast<std::size_t>(a)] != 0)
      r.fail(child_path(motion.path() + "/velocity", static_cast<std::size_t>(a)),
             std::string("expected 0 (\"") + kAxisNames[a] + "\" is constrained), got " +
                 exact_double(m.velocity[static_cast<std::size_t>(a)]));
}

// A solid's motion. Absent or {"kind": "fixed"}: fixed.
void read_motion(Reader& r, ObjectReader& solid, const Geometry& g, SolidMotion& m) {
  const Field f = solid.optional("motion");
  if (!f.value) {
    solid.put("motion", json{{"kind", "fixed"}});
    return;
  }
  ObjectReader motion(r, f, solid.resolved("motion"), "an object {\"kind\", ...}");
  const auto kind = r.choice(motion.defaulted("kind", "fixed"), {"fixed", "piston", "piston_focused", "lift", "table", "free"});
  if (!kind) {
    motion.accept_remaining_keys();
    return;
  }
  m.kind = *kind;
  motion.set_unknown_key_context("for a " + in_quotes(*kind) + " motion");
  if (*kind == "piston") {
    if (auto v = r.number(motion.required("height"), kPositive)) m.height = *v;
    if (auto v = r.number(motion.required("period"), kPositive)) m.period = *v;
    if (auto v = r.number(motion.required("depth"), kPositive)) m.depth = *v;
    if (auto v = r.number(motion.defaulted("ramp", 2.0), kNonNegative)) m.ramp = *v;
    if (auto v = r.choice(motion.defaulted("second_order", "full"), {"full", "madsen", "none"})) m.second_order = *v;
  } else if (*kind == "piston_focused") {
    if (auto v = r.number(motion.required("amplitude"), kPositive)) m.amplitude = *v;
    const auto fmin = r.number(motion.required("f_min"), kPositive);
    const Field fmax_f = motion.required("f_max");
    const auto fmax = r.number(fmax_f, kPositive);
    if (fmin) m.f_min = *fmin;
    if (fmax) m.f_max = *fmax;
    if (fmin && fmax && *fmax <= *fmin)
      r.fail(fmax_f.path, "expected a number > f_min = " + exact_double(*fmin) + ", got " + exact_double(*fmax));
    if (auto v = r.integer(motion.required("components"), closed(1, 10000))) m.components = *v;
    if (auto v = r.number(motion.required("focus_time"), kPositive)) m.focus_time = *v;
    if (auto v = r.number(motion.required("focus_x"), kPositive)) m.focus_x = *v;
    if (auto v = r.number(motion.required("depth"), kPositive)) m.depth = *v;
    if (auto v = r.number(motion.defaulted("ramp", 1.0), kNonNegative)) m.ramp = *v;
  } else if (*kind == "lift") {
    if (auto v = r.number(motion.required("speed"), kPositive)) m.speed = *v;
    if (auto v = r.number(motion.defaulted("start", 0.0), kNonNegative)) m.start = *v;
  } else if (*kind == "table") {
    const Field tf = motion.required("t");
    const json* t = r.array(tf, "an array of at least 2 increasing times (s)");
    bool ok = t != nullptr;
    if (t) {
      if (t->size() < 2) {
        r.fail(tf.path, "expected an array of at least 2 increasing times (s), got " + describe(*t));
        ok = false;
      }
      for (std::size_t i = 0; i < t->size(); ++i) {
        const auto v = r.number({&(*t)[i], child_path(tf.path, i), true});
        if (!v) {
          ok = false;
          continue;
        }
        if (!m.t.empty() && *v <= m.t.back()) {
          r.fail(child_path(tf.path, i), "expected times in increasing order: a number > " + exact_double(m.t.back()) +
                                             ", got " + exact_double(*v));
          ok = false;
        }
        m.t.push_back(*v);
      }
    }
    const int dim = g.dimension.value_or(2);
    bool any = false;
    for (int a = 0; a < dim; ++a) {
      const Field af = motion.optional(kAxisNames[a]);
      if (!af.value) continue;
      any = true;
      const json* arr = r.array(af, "an array of displacements (m), one per time");
      if (!arr) continue;
      if (ok && arr->size() != m.t.size()) {
        r.fail(af.path, "expected " + std::to_string(m.t.size()) + " displacements (one per entry of t), got " +
                            describe(*arr));
        continue;
      }
      for (std::size_t i = 0; i < arr->size(); ++i)
        if (auto v = r.number({&(*arr)[i], child_path(af.path, i), true})) m.disp[static_cast<std::size_t>(a)].push_back(*v);
    }
    if (!any) r.fail(motion.path(), std::string("a \"table\" motion needs at least one of \"x\", \"y\"") + (dim == 3 ? ", \"z\"" : ""));
  } else if (*kind == "free") {
    read_free_motion(r, motion, g, m);
  }
}

// Vertices [[x, y], ...] of a 2D solid: at least 3, inside the tank, not self-intersecting;
// clockwise ones are reversed to counter-clockwise (the resolved case keeps them as given).
bool read_vertices(Reader& r, const Field& f, const Geometry& g, SolidSpec& s) {
  const json* arr = r.array(f, "an array of at least 3 [x, y] vertices");
  if (!arr) return false;
  if (arr->size() < 3) {
    r.fail(f.path, "expected an array of at least 3 [x, y] vertices, got " + describe(*arr));
    return false;
  }
  bool ok = true;
  for (std::size_t i = 0; i < arr->size(); ++i) {
    const std::string p = child_path(f.path, i);
    const auto v = r.vector({&(*arr)[i], p, true}, 2);
    if (!v) {
      ok = false;
      continue;
    }
    for (int a = 0; a < 2; ++a) {
      if (!g.tank) continue;
      const Range inside = closed(g.tank->min[a], g.tank->max[a]);
      if (!inside.contains((*v)[a])) {
        r.fail(child_path(p, a), std::string("expected a number ") + inside.text() + " (a solid lies inside the tank along " +
                                     kAxisNames[a] + "), got " + exact_double((*v)[a]));
        ok = false;
      }
    }
    s.vertices.push_back({(*v)[0], (*v)[1]});
  }
  if (!ok) return false;
  if (const auto x = geom::self_intersection(s.vertices)) {
    r.fail(f.path, "the polygon intersects itself: edge " + std::to_string(x->first) + " (vertices " +
                       std::to_string(x->first) + "-" + std::to_string((x->first + 1) % s.vertices.size()) + ") meets edge " +
                       std::to_string(x->second) + " (vertices " + std::to_string(x->second) + "-" +
                       std::to_string((x->second + 1) % s.vertices.size()) + ")");
    return false;
  }
  const double area = geom::signed_area(s.vertices);
  if (area == 0) {
    r.fail(f.path, "the polygon has zero area");
    return false;
  }
  if (area < 0) std::reverse(s.vertices.begin(), s.vertices.end());  // fixed up to counter-clockwise
  return true;
}

bool read_solid_box(Reader& r, ObjectReader& solid, const Geometry& g, SolidSpec& s) {
  ObjectReader box = solid.object("box", true, "an object {\"lo\", \"hi\"}");
  const Field lo_f = box.required("lo"), hi_f = box.required("hi");
  const auto lo = r.vector(lo_f, g.dimension), hi = r.vector(hi_f, g.dimension);
  if (!lo || !hi || !g.dimension) return false;
  bool ok = true;
  for (int a = 0; a < *g.dimension; ++a) {
    if ((*hi)[a] <= (*lo)[a]) {
      r.fail(child_path(hi_f.path, a), "expected a number > lo[" + std::to_string(a) + "] = " + exact_double((*lo)[a]) +
                                           ", got " + exact_double((*hi)[a]));
      ok = false;
    }
    if (!g.tank) continue;
    const Range inside = closed(g.tank->min[a], g.tank->max[a]);
    for (const auto& [v, p] : {std::pair{(*lo)[a], lo_f.path}, std::pair{(*hi)[a], hi_f.path}})
      if (!inside.contains(v)) {
        r.fail(child_path(p, a), std::string("expected a number ") + inside.text() + " (a solid lies inside the tank along " +
                                     kAxisNames[a] + "), got " + exact_double(v));
        ok = false;
      }
  }
  if (!ok) return false;
  if (*g.dimension == 2) {  // a 2D box is a polygon
    s.vertices = {{(*lo)[0], (*lo)[1]}, {(*hi)[0], (*lo)[1]}, {(*hi)[0], (*hi)[1]}, {(*lo)[0], (*hi)[1]}};
  } else {
    s.is_box = true;
    s.box = Box{*lo, *hi};
  }
  return true;
}

// Solid names become gauges.csv columns S_x, S_y, S_u, S_v, S_omega, S_fx, S_fy, S_torque: gauge-name characters, unique, and
// no clash with a gauge's column.
void check_solid_name(Reader& r, const std::string& path, const std::string& name, const CaseConfig& cfg,
                      std::vector<std::pair<std::string, std::string>>& seen) {
  if (!is_gauge_name(name)) {
    r.fail(path, "expected a name of letters, digits, '_', '.' or '-' (it names gauges.csv columns), got " + in_quotes(name));
    return;
  }
  for (const auto& [n, p] : seen)
    if (n == name) r.fail(path, "duplicate solid name " + in_quotes(name) + " (also at " + p + ")");
  seen.emplace_back(name, path);
  for (const auto& gauge : cfg.gauges)
    for (const char* suffix : {"_x", "_y", "_z", "_u", "_v", "_w", "_omega", "_fx", "_fy", "_fz", "_torque"})
      if (gauge.name == name + suffix)
        r.fail(path, "solid " + in_quotes(name) + " would add the gauges.csv column " + in_quotes(gauge.name) +
                         ", which a gauge already has");
}

void read_solids(Reader& r, ObjectReader& root, const Geometry& g, CaseConfig& cfg,
                 std::vector<std::pair<std::string, std::string>>& names) {
  const Field field = root.optional("solids");
  if (!field.value) return;
  const json* solids = r.array(field, "an array of solids {\"name\", \"vertices\" or \"box\", \"motion\", \"slip\"}");
  if (!solids) return;
  json* out = root.resolved("solids");
  for (std::size_t k = 0; k < solids->size(); ++k) {
    const std::string path = child_path(field.path, k);
    ObjectReader solid(r, {&(*solids)[k], path, true}, out ? &(*out)[k] : nullptr,
                       "an object {\"name\", \"vertices\" or \"box\", \"motion\", \"slip\"}");
    SolidSpec s;
    const Field name_f = solid.required("name");
    bool ok = true;
    if (const auto name = r.string(name_f)) {
      s.name = *name;
      check_solid_name(r, name_f.path, *name, cfg, names);
    } else {
      ok = false;
    }
    const Field vf = solid.optional("vertices"), bf = solid.optional("box");
    if (vf.value && bf.value) {
      r.fail(path, "a solid has either \"vertices\" or \"box\", not both");
      solid.accept_remaining_keys();
      continue;
    }
    if (bf.value) {
      ok = read_solid_box(r, solid, g, s) && ok;
    } else if (g.dimension && *g.dimension == 3) {
      r.fail(vf.value ? vf.path : path, "a 3D solid is an axis-aligned box: expected \"box\": {\"lo\", \"hi\"}");
      ok = false;
    } else {
      ok = read_vertices(r, solid.required("vertices"), g, s) && ok;
    }
    read_motion(r, solid, g, s.motion);
    if (auto v = r.choice(solid.defaulted("slip", cfg.wall == "no_slip" ? "no_slip" : "free"), {"free", "no_slip"}))
      s.no_slip = *v == "no_slip";
    if (ok && g.spacing && g.dimension) {
      const io::Box b = geom::bounds(s, *g.dimension);
      double thinnest = INFINITY;
      for (int a = 0; a < *g.dimension; ++a) thinnest = std::min(thinnest, b.max[a] - b.min[a]);
      if (thinnest < *g.spacing)
        r.fail(path, "solid " + in_quotes(s.name) + " is thinner (" + exact_double(thinnest) +
                         " m) than particle_spacing (" + exact_double(*g.spacing) + "): it would hold no ghost particles");
    }
    if (ok) cfg.solids.push_back(std::move(s));
  }
}

void read_sponge(Reader& r, ObjectReader& root, const Geometry& g, CaseConfig& cfg) {
  const Field field = root.optional("sponge");
  if (!field.value) return;
  ObjectReader sponge = root.object("sponge", false, "an object {\"from\", \"to\", \"r\"}");
  const auto from = r.number(sponge.required("from"));
  const Field to_f = sponge.required("to");
  const auto to = r.number(to_f);
  const auto rr = r.number(sponge.defaulted("r", 10.0), kPositive);
  if (from) check_in_tank(r, sponge.path() + "/from", *from, g, 0);
  if (to) check_in_tank(r, to_f.path, *to, g, 0);
  if (!from || !to || !rr) return;
  if (*from == *to) {
    r.fail(to_f.path, "expected a number != from = " + exact_double(*from) + " (the zone has a length)");
    return;
  }
  cfg.sponge = SpongeSpec{true, *from, *to, *rr};
}

// "gate": {"speed": v, "start", "thickness", "height"}: a thin vertical plate at the front of the
// first fluid block (its max x), from the floor to `height`, lifted at `speed` from `start`:
// the solid "gate" with a "lift" motion.
void read_gate(Reader& r, ObjectReader& root, const Geometry& g, CaseConfig& cfg,
               std::vector<std::pair<std::string, std::string>>& names) {
  const Field field = root.optional("gate");
  if (!field.value) return;
  ObjectReader gate = root.object("gate", false, "an object {\"speed\", \"start\", \"thickness\", \"height\"}");
  const auto speed = r.number(gate.required("speed"), kPositive);
  const auto start = r.number(gate.defaulted("start", 0.0), kNonNegative);
  const Field th_f = g.spacing ? gate.defaulted("thickness", 3 * *g.spacing) : gate.optional("thickness");
  const auto thickness = r.number(th_f, kPositive);
  const Field h_f = g.tank ? gate.defaulted("height", g.tank->max[1] - g.tank->min[1]) : gate.optional("height");
  const auto height = r.number(h_f, kPositive);
  if (!speed || !start || !thickness || !height || !g.tank || !g.dimension || cfg.fluid_blocks.empty()) return;
  const Box& col = cfg.fluid_blocks.front();
  const double x0 = col.max[0], y0 = g.tank->min[1];
  if (x0 + *thickness > g.tank->max[0]) {
    r.fail(th_f.path, "the gate (from the column's front x = " + exact_double(x0) + ") would reach past the tank's end x = " +
                          exact_double(g.tank->max[0]));
    return;
  }
  if (y0 + *height > g.tank->max[1]) {
    r.fail(h_f.path, "expected a number <= the tank height " + exact_double(g.tank->max[1] - y0) + ", got " +
                         exact_double(*height));
    return;
  }
  if (g.spacing && *thickness < *g.spacing) {
    r.fail(th_f.path, "expected a thickness >= particle_spacing (" + exact_double(*g.spacing) + "), got " +
                          exact_double(*thickness));
    return;
  }
  SolidSpec s;
  s.name = "gate";
  check_solid_name(r, field.path, s.name, cfg, names);
  if (*g.dimension == 2) {
    s.vertices = {{x0, y0}, {x0 + *thickness, y0}, {x0 + *thickness, y0 + *height}, {x0, y0 + *height}};
  } else {
    s.is_box = true;
    s.box.min = {x0, y0, g.tank->min[2]};
    s.box.max = {x0 + *thickness, y0 + *height, g.tank->max[2]};
  }
  s.motion.kind = "lift";
  s.motion.speed = *speed;
  s.motion.start = *start;
  s.no_slip = cfg.wall == "no_slip";
  cfg.solids.push_back(std::move(s));
}

void read_decomposition(Reader& r, ObjectReader& root, const Geometry& g, CaseConfig& cfg) {
  ObjectReader decomposition = root.object("decomposition", false, "an object {\"grid\", \"bounds\"}");
  // Optional interior subdomain boundaries per axis, {"x": [...], "y": [...]}: strictly
  // increasing coordinates; K-1 of them along x for a K x M grid (checked against the grid by the
  // engine, which knows the rank count for "auto").
  const Field bounds = decomposition.optional("bounds");
  if (bounds.value) {
    ObjectReader b(r, bounds, nullptr, "an object {\"x\", \"y\"[, \"z\"]}");
    const char* names[3] = {"x", "y", "z"};
    const int dim = g.dimension.value_or(3);
    for (int a = 0; a < dim; ++a) {
      const Field axis = b.optional(names[a]);
      if (!axis.value) continue;
      if (!axis.value->is_array()) {
        r.wrong_type(axis, "an array of increasing numbers");
        continue;
      }
      std::vector<double> v;
      for (std::size_t i = 0; i < axis.value->size(); ++i)
        if (const auto x = r.number({&(*axis.value)[i], child_path(axis.path, i), true})) {
          if (!v.empty() && *x <= v.back()) r.fail(child_path(axis.path, i), "expected boundaries in increasing order");
          v.push_back(*x);
        }
      cfg.decomposition_bounds[static_cast<std::size_t>(a)] = v;
    }
  }
  const Field grid = decomposition.defaulted("grid", "auto");
  if (!grid.value || *grid.value == "auto") return;
  const std::string expected =
      "\"auto\" or an array of " + (g.dimension ? std::to_string(*g.dimension) + " " : "") + "integers >= 1";
  if (!grid.value->is_array() || (g.dimension && grid.value->size() != static_cast<std::size_t>(*g.dimension))) {
    r.wrong_type(grid, expected);
    return;
  }
  for (std::size_t i = 0; i < grid.value->size(); ++i)
    if (const auto n = r.integer({&(*grid.value)[i], child_path(grid.path, i), true}, at_least(1)))
      cfg.decomposition_grid.push_back(*n);
}

void read_load_balance(Reader& r, ObjectReader& root, CaseConfig& cfg) {
  ObjectReader lb = root.object("load_balance", false, "an object");
  if (auto v = r.choice(lb.defaulted("measure", "none"), {"particles", "time", "cpu_time", "none"})) cfg.lb_measure = *v;
  if (auto v = r.number(lb.defaulted("tolerance", 0.1), kNonNegative)) cfg.lb_tolerance = *v;  // e_d = 0: balance always (seed §5.1)
  if (auto v = r.integer(lb.defaulted("interval", 10), at_least(1))) cfg.lb_interval = *v;
  if (auto v = r.boolean(lb.defaulted("initial", false))) cfg.lb_initial = *v;
  if (auto v = r.choice(lb.defaulted("step", "crossing"), {"crossing", "spacing"})) cfg.lb_step = *v;
}

void read_telemetry(Reader& r, ObjectReader& root, CaseConfig& cfg) {
  ObjectReader telemetry = root.object("telemetry", false, "an object {\"interval\"}");
  if (auto v = r.integer(telemetry.defaulted("interval", 1), at_least(1))) cfg.telemetry_interval = *v;
}

// accuracy_target: upper bounds on the magnitude of the error metrics that
// tests/validation/metrics.py defines (the study picks each shipped case's cheapest model that
// meets them), and a free-text "basis". Any subset of the metrics; unknown names are errors.
const std::vector<std::string>& accuracy_metrics() {
  static const std::vector<std::string> names = {"front_rms_H",   "front_lead_H",    "plateau_err",
                                                 "noise",         "impact_peak_err", "impact_time_err",
                                                 "p_rms_marrone", "p_rms_marrone_low", "min_pair_dx_below", "hydrostatic_err",
                                                 "surface_drift_dx", "wave_a1_err",     "wave_a2_err",
                                                 "wave_phase_T",  "wave_decay_per_L", "wave_reflection", "focus_crest_err",
                                                 "focus_time_err", "wedge_v20_err", "wedge_peak_err",
                                                 "wedge_peak_time_err", "crossings"};
  return names;
}

void read_accuracy_target(Reader& r, ObjectReader& root, CaseConfig& cfg) {
  const Field f = root.optional("accuracy_target");
  if (!f.value) return;
  ObjectReader t = root.object("accuracy_target", false, "an object of metric bounds");
  for (const auto& name : accuracy_metrics())
    if (auto v = r.number(t.optional(name), kNonNegative)) cfg.accuracy_target.emplace_back(name, *v);
  r.string(t.optional("basis"));
}

struct ReadResult {
  CaseConfig config;
  std::vector<CaseProblem> problems;
};

ReadResult read_case(const json& doc) {
  Reader r;
  CaseConfig cfg;
  cfg.resolved = doc;
  {
    ObjectReader root(r, {&doc, "", true}, &cfg.resolved, "a JSON object (the case)");
    Geometry g;
    g.dimension = r.integer(root.required("dimension"), closed(2, 3));
    if (g.dimension) cfg.dimension = *g.dimension;

    const Field gravity = g.dimension ? root.defaulted("gravity", *g.dimension == 2 ? json{0.0, -kGravity}
                                                                                    : json{0.0, -kGravity, 0.0})
                                      : root.optional("gravity");
    g.gravity = r.vector(gravity, g.dimension);
    if (g.gravity) cfg.gravity = *g.gravity;

    g.spacing = r.number(root.required("particle_spacing"), kPositive);
    if (g.spacing) cfg.particle_spacing = *g.spacing;

    g.tank = read_tank(r, root, g, cfg);
    check_spacing_fits_tank(r, g);
    read_fluid_blocks(r, root, g, cfg);
    read_fluid(r, root, g, cfg);
    read_time(r, root, cfg);
    read_physics(r, root, cfg);
    read_output(r, root, cfg);
    read_gauges(r, root, g, cfg);
    {
      std::vector<std::pair<std::string, std::string>> solid_names;
      read_solids(r, root, g, cfg, solid_names);
      read_gate(r, root, g, cfg, solid_names);
      read_sponge(r, root, g, cfg);
    }
    read_decomposition(r, root, g, cfg);
    read_load_balance(r, root, cfg);
    read_telemetry(r, root, cfg);
    read_accuracy_target(r, root, cfg);

    // Carried into the resolved case untouched.
    r.string(root.optional("name"));
    r.string(root.optional("description"));
    const Field target = root.optional("target");
    if (target.value && !target.value->is_object()) r.wrong_type(target, "an object (an accuracy target)");
  }  // root's destructor reports unknown top-level keys
  return {std::move(cfg), std::move(r.problems)};
}

// ---------------------------------------------------------------------------------------------
// Overrides and files

std::vector<std::string> split_dotted(std::string_view key) {
  std::vector<std::string> segments;
  std::size_t start = 0;
  while (true) {
    const auto dot = key.find('.', start);
    segments.emplace_back(key.substr(start, dot == std::string_view::npos ? dot : dot - start));
    if (dot == std::string_view::npos) return segments;
    start = dot + 1;
  }
}

std::optional<std::size_t> parse_index(const std::string& s) {
  std::size_t index = 0;
  const auto res = std::from_chars(s.data(), s.data() + s.size(), index);
  if (s.empty() || res.ec != std::errc() || res.ptr != s.data() + s.size()) return {};
  return index;
}

// Parse with a callback that records duplicate object keys: nlohmann keeps the last of them
// silently, and a case file that says "alpha" twice should not quietly mean the second one.
json parse_rejecting_duplicates(const std::string& text, std::vector<CaseProblem>& duplicates) {
  struct Frame {
    bool is_object;
    std::string path;
    std::set<std::string> keys;
    std::string key;        // objects: the key being read
    std::size_t index = 0;  // arrays: the entry being read
  };
  std::vector<Frame> stack;
  const auto next_path = [&] {
    if (stack.empty()) return std::string();
    const Frame& top = stack.back();
    return top.is_object ? child_path(top.path, top.key) : child_path(top.path, top.index);
  };
  const auto advance = [&] {
    if (!stack.empty() && !stack.back().is_object) ++stack.back().index;
  };
  const json::parser_callback_t callback = [&](int, json::parse_event_t event, json& parsed) {
    switch (event) {
      case json::parse_event_t::object_start:
      case json::parse_event_t::array_start:
        stack.push_back({event == json::parse_event_t::object_start, next_path(), {}, {}, 0});
        break;
      case json::parse_event_t::object_end:
      case json::parse_event_t::array_end:
        stack.pop_back();
        advance();
        break;
      case json::parse_event_t::key: {
        Frame& top = stack.back();
        top.key = parsed.get<std::string>();
        if (!top.keys.insert(top.key).second)
          duplicates.push_back({child_path(top.path, top.key), "duplicate key " + in_quotes(top.key) +
                                                                   " (JSON parsers keep only one of them)"});
        break;
      }
      case json::parse_event_t::value:
        advance();
        break;
    }
    return true;
  };
  return json::parse(text, callback);
}

std::string summarize(const std::vector<CaseProblem>& problems) {
  if (problems.empty()) return "invalid case";
  const auto& first = problems.front();
  std::string text = (first.path.empty() ? "(root)" : first.path) + ": " + first.message;
  if (problems.size() > 1) text += " (and " + std::to_string(problems.size() - 1) + " more)";
  return text;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Public interface

CaseError::CaseError(std::vector<CaseProblem> problems)
    : std::runtime_error(summarize(problems)), problems_(std::move(problems)) {}

void apply_override(json& doc, const std::string& key_equals_value) {
  const auto eq = key_equals_value.find('=');
  const std::string key = key_equals_value.substr(0, eq);
  const std::vector<std::string> segments = split_dotted(key);
  std::string pointer;
  for (const auto& s : segments) pointer = child_path(pointer, s);
  if (key.empty()) pointer.clear();
  const auto fail = [&](const std::string& why) {
    throw CaseError({{pointer, "--set " + in_quotes(key_equals_value) + ": " + why}});
  };

  if (eq == std::string::npos) fail("expected KEY=VALUE");
  if (key.empty()) fail("empty KEY (expected KEY=VALUE, e.g. time.end=2)");
  if (std::find(segments.begin(), segments.end(), "") != segments.end())
    fail("empty segment in KEY " + in_quotes(key));

  const std::string text = key_equals_value.substr(eq + 1);
  json value = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (value.is_discarded()) value = text;

  json* node = &doc;
  std::string at;  // pointer of *node, for messages
  for (const auto& segment : segments) {
    if (node->is_object()) {
      // Missing keys are created so that e.g. physics.alpha works without a physics block; the
      // validator still refuses a misspelt one. The {} placeholder is replaced by the value at
      // the last segment, or indexed into by the next one.
      const auto it = node->find(segment);
      node = it != node->end() ? &*it : &((*node)[segment] = json::object());
      at = child_path(at, segment);
    } else if (node->is_array()) {
      const auto index = parse_index(segment);
      if (!index) fail((at.empty() ? "(root)" : at) + " is an array; expected an index, got " + in_quotes(segment));
      if (*index >= node->size())
        fail("index " + segment + " is out of range: " + (at.empty() ? "(root)" : at) + " has " +
             std::to_string(node->size()) + " entries");
      node = &(*node)[*index];
      at = child_path(at, *index);
    } else {
      fail("cannot index into " + (at.empty() ? "(root)" : at) + ", which is " + describe(*node) +
           " (not an object or array)");
    }
  }
  *node = std::move(value);
}

std::vector<CaseProblem> validate_case(const json& doc) { return read_case(doc).problems; }

CaseConfig parse_case(const json& doc) {
  ReadResult result = read_case(doc);
  if (!result.problems.empty()) throw CaseError(std::move(result.problems));
  return std::move(result.config);
}

json read_case_file(const std::filesystem::path& file, const std::vector<std::string>& overrides) {
  // A directory opens fine as an ifstream on Linux and then reads as empty; say what it is instead.
  std::error_code ec;
  if (std::filesystem::is_directory(file, ec)) throw CaseError({{"", "cannot read " + file.string() + ": it is a directory"}});
  std::ifstream in(file, std::ios::binary);
  if (!in) throw CaseError({{"", "cannot read " + file.string()}});
  const std::string text{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  if (in.bad()) throw CaseError({{"", "cannot read " + file.string()}});

  std::vector<CaseProblem> duplicates;
  json doc;
  try {
    doc = parse_rejecting_duplicates(text, duplicates);
  } catch (const json::parse_error& e) {
    std::string message = e.what();  // "[json.exception.parse_error.101] parse error at line ..."
    if (const auto bracket = message.find("] "); bracket != std::string::npos) message.erase(0, bracket + 2);
    throw CaseError({{"", "invalid JSON in " + file.string() + " at byte " + std::to_string(e.byte) + ": " +
                              utf8_or_replaced(message)}});
  } catch (const json::exception& e) {  // e.g. a number too large for a double
    throw CaseError({{"", "invalid JSON in " + file.string() + ": " + utf8_or_replaced(e.what())}});
  }
  if (!duplicates.empty()) throw CaseError(std::move(duplicates));

  for (const auto& o : overrides) apply_override(doc, o);
  return doc;
}

CaseConfig load_case(const std::filesystem::path& file, const std::vector<std::string>& overrides) {
  return parse_case(read_case_file(file, overrides));
}

}  // namespace sph::io
