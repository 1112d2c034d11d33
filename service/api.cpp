#include "api.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <httplib.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <atomic>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <regex>
#include <sstream>

#include "accuracy.hpp"
#include "archive.hpp"
#include "case_service.hpp"
#include "http_server.hpp"
#include "io/case.hpp"
#include "sha256.hpp"
#include "snapshot_view.hpp"
#include "util.hpp"

namespace sph::service {
namespace {

using httplib::Request;
using httplib::Response;
using HandlerResponse = httplib::Server::HandlerResponse;

constexpr const char* k_problem_base = "https://sph-engine.invalid/problems/";

// Bytes that are not UTF-8 (an engine's stderr, a file name) become U+FFFD instead of throwing.
std::string dump_json(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

void send_json(Response& res, int status, const json& body) {
  res.status = status;
  res.set_content(dump_json(body), "application/json");
}

// RFC 7807 problem details; `errors` lists {path, message} pairs when there are several.
void problem(Response& res, int status, const std::string& slug, const std::string& title,
             const std::string& detail = "", json errors = nullptr) {
  json p = {{"type", k_problem_base + slug}, {"title", title}, {"status", status}};
  if (!detail.empty()) p["detail"] = detail;
  if (!errors.is_null()) p["errors"] = std::move(errors);
  res.status = status;
  res.set_content(dump_json(p), "application/problem+json");
}

// A request that still has its body unread when answered: close the connection after the
// answer, else the body's bytes would be read as the next request.
bool has_body(const Request& req) {
  if (req.has_header("Transfer-Encoding")) return true;
  const std::string len = req.get_header_value("Content-Length");
  return !len.empty() && len != "0";
}

// "application/json" or "application/SOMETHING+json", parameters (charset=utf-8) allowed.
bool is_json_media_type(const std::string& content_type) {
  std::string t = trim(content_type.substr(0, content_type.find(';')));
  std::transform(t.begin(), t.end(), t.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return t == "application/json" ||
         (t.rfind("application/", 0) == 0 && t.size() > 17 && t.compare(t.size() - 5, 5, "+json") == 0);
}

std::optional<std::int64_t> parse_i64(const std::string& s) {
  std::int64_t v = 0;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size()) return std::nullopt;
  return v;
}

std::optional<double> parse_f64(const std::string& s) {
  if (s.empty()) return std::nullopt;
  std::size_t used = 0;
  double v = 0;
  try {
    v = std::stod(s, &used);
  } catch (...) {
    return std::nullopt;
  }
  if (used != s.size() || !std::isfinite(v)) return std::nullopt;
  return v;
}

// Reads an optional integer query parameter within [lo, hi]; sets a 400 answer when invalid.
bool int_param(const Request& req, Response& res, const char* name, std::int64_t lo,
               std::int64_t hi, std::optional<std::int64_t>& out) {
  if (!req.has_param(name)) return true;
  auto v = parse_i64(req.get_param_value(name));
  if (!v || *v < lo || *v > hi) {
    problem(res, 400, "invalid-parameter", "invalid query parameter",
            std::string(name) + ": expected an integer in [" + std::to_string(lo) + ", " +
                std::to_string(hi) + "]");
    return false;
  }
  out = v;
  return true;
}

bool num_param(const Request& req, Response& res, const char* name, std::optional<double>& out) {
  if (!req.has_param(name)) return true;
  auto v = parse_f64(req.get_param_value(name));
  if (!v) {
    problem(res, 400, "invalid-parameter", "invalid query parameter",
            std::string(name) + ": expected a finite number (seconds of simulated time)");
    return false;
  }
  out = v;
  return true;
}

// bins/agg/from/to/from_step/to_step, shared by /heatmap and /steps.
bool range_params(const Request& req, Response& res, RangeQuery& q, int default_bins) {
  std::optional<std::int64_t> bins, from_step, to_step;
  if (!int_param(req, res, "bins", 1, 10000, bins)) return false;
  if (!int_param(req, res, "from_step", 0, INT64_MAX, from_step)) return false;
  if (!int_param(req, res, "to_step", 0, INT64_MAX, to_step)) return false;
  if (!num_param(req, res, "from", q.t_from) || !num_param(req, res, "to", q.t_to)) return false;
  q.bins = static_cast<int>(bins.value_or(default_bins));
  q.step_from = from_step;
  q.step_to = to_step;
  if (req.has_param("agg")) {
    const auto a = req.get_param_value("agg");
    if (a == "mean")
      q.agg = Agg::mean;
    else if (a == "max")
      q.agg = Agg::max;
    else {
      problem(res, 400, "invalid-parameter", "invalid query parameter",
              "agg: expected \"mean\" or \"max\"");
      return false;
    }
  }
  return true;
}

double progress_of(const CaseRecord& c) {
  if (c.state == CaseState::completed) return 1.0;
  if (!c.time_end || *c.time_end <= 0 || !c.last_t) return 0.0;
  return std::clamp(*c.last_t / *c.time_end, 0.0, 1.0);
}

template <class T>
json opt(const std::optional<T>& v) {
  return v ? json(*v) : json(nullptr);
}

// [A-Za-z0-9][A-Za-z0-9._-]{0,200}, without "..".
bool safe_artifact_name(const std::string& name) {
  if (name.empty() || name.size() > 201 || name.find("..") != std::string::npos) return false;
  if (!std::isalnum(static_cast<unsigned char>(name[0]))) return false;
  return std::all_of(name.begin(), name.end(), [](unsigned char c) {
    return std::isalnum(c) || c == '.' || c == '_' || c == '-';
  });
}

std::string artifact_kind(const std::string& name) {
  auto ends = [&](const char* suffix) {
    const std::string s = suffix;
    return name.size() >= s.size() && name.compare(name.size() - s.size(), s.size(), s) == 0;
  };
  if (ends(".h5")) return "snapshot";
  if (ends(".xdmf")) return "xdmf";
  if (ends(".log")) return "log";
  if (name == "case.json") return "case";
  if (name == "summary.json") return "summary";
  if (name == "telemetry.ndjson") return "telemetry";
  if (name == "gauges.csv") return "gauges";
  return "other";
}

std::string content_type_for(const std::string& name) {
  const std::string kind = artifact_kind(name);
  if (kind == "snapshot") return "application/x-hdf5";
  if (kind == "xdmf") return "application/xml";
  if (kind == "log") return "text/plain; charset=utf-8";
  if (kind == "telemetry") return "application/x-ndjson";
  if (kind == "gauges") return "text/csv";
  if (name.size() > 5 && name.compare(name.size() - 5, 5, ".json") == 0) return "application/json";
  return "application/octet-stream";
}

// JSON array of numbers, or nulls for values that are not finite.
json number_array(const std::vector<double>& v) {
  json a = json::array();
  for (double x : v) a.push_back(std::isfinite(x) ? json(x) : json(nullptr));
  return a;
}

// ---------------------------------------------------------------- POST /cases

}  // namespace

void submit_case(ApiContext& ctx, const Request& req, const std::string& text, Response& res) {
  std::optional<std::string> key;
  if (req.has_header("Idempotency-Key")) key = req.get_header_value("Idempotency-Key");
  const auto out = CaseService(ctx.store, ctx.queue, ctx.config).submit(text, key);
  if (!out.accepted) {
    const auto& p = out.problem;
    problem(res, p.status, p.slug, p.title, p.detail, p.errors);
    return;
  }
  if (out.accepted->replayed) res.set_header("Idempotent-Replayed", "true");
  res.status = out.accepted->status;
  res.set_header("Location", case_path(out.accepted->id));
  res.set_content(out.accepted->body, "application/json");
}

namespace {

// ---------------------------------------------------------------- per-case reads

std::optional<CaseRecord> find_case(ApiContext& ctx, const Request& req, Response& res) {
  auto id = parse_i64(req.matches[1]);
  std::optional<CaseRecord> c;
  if (id) c = ctx.store.get_case(*id);
  if (!c) problem(res, 404, "not-found", "no such case", "case " + std::string(req.matches[1]));
  return c;
}

void get_heatmap(ApiContext& ctx, const Request& req, Response& res) {
  auto c = find_case(ctx, req, res);
  if (!c) return;
  Metric metric = Metric::sph_time;
  if (req.has_param("metric")) {
    auto m = parse_metric(req.get_param_value("metric"));
    if (!m) {
      std::string names;  // "sph_time, ..., n_fluid or n_total", from the one list (store.cpp)
      for (int i = 0; i < k_metric_count; ++i)
        names += std::string(i == 0 ? "" : i + 1 == k_metric_count ? " or " : ", ") + to_string(static_cast<Metric>(i));
      problem(res, 400, "invalid-parameter", "invalid query parameter", "metric: expected " + names);
      return;
    }
    metric = *m;
  }
  RangeQuery q;
  if (!range_params(req, res, q, 500)) return;
  const Heatmap h = ctx.store.heatmap(c->id, metric, q);
  json values = json::array();
  const auto R = static_cast<std::size_t>(std::max(h.ranks, 0));
  for (std::size_t j = 0; j < h.step.size(); ++j) {
    json row = json::array();
    for (std::size_t r = 0; r < R; ++r) {
      const double v = h.values[j * R + r];
      row.push_back(std::isfinite(v) ? json(v) : json(nullptr));
    }
    values.push_back(std::move(row));
  }
  send_json(res, 200,
            {{"id", c->id},
             {"metric", to_string(metric)},
             {"agg", h.agg == Agg::max ? "max" : "mean"},
             {"ranks", h.ranks},
             {"bins", h.step.size()},
             {"steps_in_range", h.steps_in_range},
             {"state", to_string(c->state)},
             {"step", h.step},
             {"step_end", h.step_end},
             {"count", h.count},
             {"t", number_array(h.t)},
             {"t_end", number_array(h.t_end)},
             {"values", std::move(values)}});
}

void get_steps(ApiContext& ctx, const Request& req, Response& res) {
  auto c = find_case(ctx, req, res);
  if (!c) return;
  RangeQuery q;
  if (!range_params(req, res, q, 1000)) return;
  const StepSeries s = ctx.store.step_series(c->id, q);
  send_json(res, 200,
            {{"id", c->id},
             {"agg", q.agg == Agg::max ? "max" : "mean"},
             {"bins", s.step.size()},
             {"steps_in_range", s.steps_in_range},
             {"state", to_string(c->state)},
             {"step", s.step},
             {"step_end", s.step_end},
             {"count", s.count},
             {"t", number_array(s.t)},
             {"t_end", number_array(s.t_end)},
             {"dt", number_array(s.dt)},
             {"wall_time", number_array(s.wall_time)},
             {"e_max", number_array(s.e_max)},
             {"sph_time_max", number_array(s.sph_time_max)},
             {"sph_time_mean", number_array(s.sph_time_mean)},
             {"sph_cpu_max", number_array(s.sph_cpu_max)},
             {"comm_time_max", number_array(s.comm_time_max)},
             {"comm_time_mean", number_array(s.comm_time_mean)},
             {"lb_time_max", number_array(s.lb_time_max)},
             {"n_total", number_array(s.n_total)}});
}

void get_summary(ApiContext& ctx, const Request& req, Response& res) {
  auto c = find_case(ctx, req, res);
  if (!c) return;
  const TelemetryTotals t = ctx.store.totals(c->id);
  json per_rank = json::array();
  for (const auto& r : t.per_rank)
    per_rank.push_back({{"rank", r.rank},
                        {"steps", r.steps},
                        {"sph_time", r.sph_time},
                        {"sph_cpu", r.sph_cpu},
                        {"comm_time", r.comm_time},
                        {"lb_time", r.lb_time},
                        {"n_fluid", r.n_fluid_last},
                        {"n_total", r.n_total_last}});
  const double share = t.wall_time_s > 0 ? t.lb_time_max_sum / t.wall_time_s : 0.0;
  json telemetry = {{"steps", t.steps},
                    {"last_step", opt(t.last_step)},
                    {"sim_time", opt(t.last_t)},
                    {"wall_time_s", t.wall_time_s},
                    {"critical_path_s", t.critical_path_s},
                    {"sph_time_critical_s", t.sph_time_max_sum},
                    {"load_balance",
                     {{"e_max_mean", t.e_max_mean},
                      {"e_max_max", t.e_max_max},
                      {"check_time_share", share}}},
                    {"per_rank", per_rank}};
  const json engine = c->summary ? *c->summary : json(nullptr);
  auto from_engine = [&](const char* key, const json& fallback) {
    if (engine.is_object() && engine.contains(key)) return engine[key];
    return fallback;
  };
  json lb = telemetry["load_balance"];
  if (engine.is_object() && engine.contains("load_balance") && engine["load_balance"].is_object())
    lb = engine["load_balance"];
  json critical = t.critical_path_s;
  if (lb.is_object() && lb.contains("critical_path_s")) critical = lb["critical_path_s"];
  send_json(res, 200,
            {{"id", c->id},
             {"state", to_string(c->state)},
             {"steps", from_engine("steps", t.steps)},
             {"sim_time", from_engine("sim_time", opt(t.last_t))},
             {"wall_time_s", from_engine("wall_time_s", t.wall_time_s)},
             {"critical_path_s", critical},
             {"load_balance", lb},
             {"per_rank", from_engine("per_rank", per_rank)},
             {"telemetry", telemetry},
             {"engine", engine}});
}

void get_gauges(ApiContext& ctx, const Request& req, Response& res) {
  auto c = find_case(ctx, req, res);
  if (!c) return;
  std::optional<std::int64_t> max_points;
  if (!int_param(req, res, "max_points", 1, 1000000, max_points)) return;
  json names = json::array(), t = json::array(), series = json::object();
  std::ifstream in(ctx.queue.case_dir(c->id) / "gauges.csv");
  std::vector<std::string> cols;
  std::vector<std::vector<json>> rows;
  std::string line;
  if (in && std::getline(in, line)) {
    std::stringstream hs(trim(line));
    std::string col;
    while (std::getline(hs, col, ',')) cols.push_back(trim(col));
    while (std::getline(in, line)) {
      // The engine writes while we read (a row per gauge interval, flushed): a last line
      // without its newline is a row still being written, cut anywhere, even inside a number.
      if (in.eof()) break;
      if (trim(line).empty()) continue;
      std::stringstream ls(line);
      std::vector<json> vals;
      std::string cell;
      while (std::getline(ls, cell, ',')) {
        auto v = parse_f64(trim(cell));
        vals.push_back(v ? json(*v) : json(nullptr));
      }
      if (vals.size() == cols.size()) rows.push_back(std::move(vals));  // skip a torn last row
    }
  }
  std::size_t stride = 1;
  if (max_points && rows.size() > static_cast<std::size_t>(*max_points))
    stride = (rows.size() + static_cast<std::size_t>(*max_points) - 1) /
             static_cast<std::size_t>(*max_points);
  for (std::size_t k = 1; k < cols.size(); ++k) {
    names.push_back(cols[k]);
    series[cols[k]] = json::array();
  }
  for (std::size_t i = 0; i < rows.size(); i += stride) {
    t.push_back(rows[i][0]);
    for (std::size_t k = 1; k < cols.size(); ++k) series[cols[k]].push_back(rows[i][k]);
  }
  send_json(res, 200, {{"id", c->id}, {"names", names}, {"t", t}, {"series", series}});
}

// GET /cases/{id}/snapshots/{name}?max_points=N (default 100000): a downsampled view of one
// snapshot for the page's particle viewer, so that the page never loads a whole HDF5 file.
// The JSON is written by hand with 7 significant digits (float precision: a 100,000-point view
// is about 3 MB) and sent by a content provider, so httplib does not brotli it per request.
void get_snapshot_view(ApiContext& ctx, const Request& req, Response& res) {
  auto c = find_case(ctx, req, res);
  if (!c) return;
  const std::string name = req.matches[2];
  if (!safe_artifact_name(name) || artifact_kind(name) != "snapshot") {
    problem(res, 400, "invalid-snapshot-name", "invalid snapshot name",
            "a snapshot is a .h5 file listed by /artifacts with kind \"snapshot\"");
    return;
  }
  std::optional<std::int64_t> max_points;
  if (!int_param(req, res, "max_points", 1, 1000000, max_points)) return;
  const auto file = ctx.queue.case_dir(c->id) / name;
  struct stat st {};
  if (::lstat(file.c_str(), &st) != 0) {
    problem(res, 404, "not-found", "no such snapshot", name);
    return;
  }
  // As for artifacts: a link (symbolic or hard) is someone else's file.
  if (!S_ISREG(st.st_mode) || st.st_nlink != 1) {
    problem(res, 403, "artifact-refused", "snapshot refused", "only the engine's own regular files are read");
    return;
  }
  SnapshotView v;
  try {
    v = read_snapshot_view(file, static_cast<std::uint64_t>(max_points.value_or(100000)));
  } catch (const std::exception& e) {
    problem(res, 422, "unreadable-snapshot", "the snapshot cannot be read", name + ": " + e.what());
    return;
  }
  auto text = std::make_shared<std::string>();
  text->reserve(64 + v.size() * 40);
  char buf[32];
  auto number = [&](double x) {
    if (!std::isfinite(x)) {
      *text += "null";
      return;
    }
    const int n = std::snprintf(buf, sizeof buf, "%.7g", x);
    text->append(buf, static_cast<std::size_t>(n));
  };
  auto array = [&](const char* key, const std::vector<float>& a) {
    *text += ",\"";
    *text += key;
    *text += "\":[";
    for (std::size_t i = 0; i < a.size(); ++i) {
      if (i) *text += ',';
      number(static_cast<double>(a[i]));
    }
    *text += ']';
  };
  *text += dump_json(json{{"id", c->id}, {"name", name}, {"time", v.time}, {"step", v.step},
                          {"dimension", v.dimension}, {"n_total", v.n_total}, {"n", v.size()},
                          {"stride", v.stride}});
  text->pop_back();  // the closing brace: the arrays follow
  array("position", v.position);
  array("pressure", v.pressure);
  array("speed", v.speed);
  *text += '}';
  res.status = 200;
  res.set_content_provider(
      text->size(), "application/json",
      [text](std::size_t offset, std::size_t length, httplib::DataSink& sink) {
        return sink.write(text->data() + offset, std::min(length, text->size() - offset));
      });
}

// A small file of the case folder (case.resolved.json, gauges.csv), refused when it is a link
// (symbolic or hard) as the artifact routes refuse it; nullopt when absent or refused.
std::optional<std::string> read_case_file(const std::filesystem::path& dir, const std::string& name) {
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd < 0) return std::nullopt;
  const int fd = ::openat(dfd, name.c_str(), O_RDONLY | O_NOFOLLOW | O_CLOEXEC | O_NONBLOCK);
  ::close(dfd);
  if (fd < 0) return std::nullopt;
  struct stat st {};
  std::optional<std::string> text;
  if (::fstat(fd, &st) == 0 && S_ISREG(st.st_mode) && st.st_nlink == 1) {
    text.emplace();
    char buf[64 * 1024];
    for (ssize_t n; (n = ::read(fd, buf, sizeof buf)) > 0;) text->append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  return text;
}

// GET /cases/{id}/accuracy: the study's metrics (accuracy.hpp, after tests/validation/metrics.py)
// from the case's gauges.csv (live while it runs: rows so far) and the resolved case, against
// the references the service reads from reference_dir(), with the case's accuracy_target.
void get_accuracy(ApiContext& ctx, const Request& req, Response& res) {
  auto c = find_case(ctx, req, res);
  if (!c) return;
  std::optional<std::int64_t> max_points;  // of each curve's run (every k-th row, and the last)
  if (!int_param(req, res, "max_points", 2, 1000000, max_points)) return;
  static std::mutex refs_mutex;
  static std::optional<References> refs;
  {
    std::lock_guard lock(refs_mutex);
    if (!refs) {
      try {
        refs = load_references(reference_dir());
      } catch (const std::exception& e) {
        problem(res, 503, "references-unavailable", "the accuracy references cannot be read", e.what());
        return;
      }
    }
  }
  const auto dir = ctx.queue.case_dir(c->id);
  json resolved;
  std::string source = "case.resolved.json";
  if (auto text = read_case_file(dir, "case.resolved.json")) resolved = json::parse(*text, nullptr, false);
  if (!resolved.is_object() && c->summary && c->summary->is_object() && c->summary->contains("resolved_case")) {
    resolved = (*c->summary)["resolved_case"];
    source = "summary.json";
  }
  if (!resolved.is_object()) {
    if (auto text = read_case_file(dir, "case.json")) resolved = json::parse(*text, nullptr, false);
    source = "case.json";
  }
  json body = {{"id", c->id}, {"state", to_string(c->state)}, {"complete", c->state == CaseState::completed},
               {"case_from", source}, {"gauge_rows", 0}, {"sim_time", nullptr},
               {"references", References::file_names()}, {"metrics", json::object()}, {"targets", json::object()},
               {"curves", json::array()}};
  const auto gauges_text = read_case_file(dir, "gauges.csv");
  if (!resolved.is_object() || !gauges_text) {
    body["case_from"] = resolved.is_object() ? json(source) : json(nullptr);
    send_json(res, 200, body);
    return;
  }
  try {
    const Table g = parse_csv(*gauges_text, true);
    body["gauge_rows"] = g.rows;
    if (g.rows && g.has("t")) body["sim_time"] = g.at("t").back();
    body["metrics"] = accuracy_metrics(resolved, g, *refs);
    body["curves"] = accuracy_curves(resolved, g, *refs, static_cast<std::size_t>(max_points.value_or(2000)));
  } catch (const std::exception& e) {
    problem(res, 422, "unreadable-gauges", "the case's gauges cannot be evaluated", e.what());
    return;
  }
  // The case's own accuracy_target (bounds on these metrics, as the validation tests use them).
  if (resolved.contains("accuracy_target") && resolved["accuracy_target"].is_object())
    for (const auto& [k, bound] : resolved["accuracy_target"].items()) {
      if (!bound.is_number() || !body["metrics"].contains(k) || !body["metrics"][k].is_number()) continue;
      const double v = body["metrics"][k].get<double>();
      body["targets"][k] = {{"bound", bound}, {"value", v}, {"met", std::abs(v) <= bound.get<double>()}};
    }
  send_json(res, 200, body);
}

// GET /cases/{id}/archive: the whole case folder as case-<id>.tar.gz, streamed (archive.hpp:
// bounded memory; links and non-plain names left out, as the artifact routes refuse them).
void get_archive(ApiContext& ctx, const Request& req, Response& res) {
  auto c = find_case(ctx, req, res);
  if (!c) return;
  const std::string root = "case-" + std::to_string(c->id);
  std::shared_ptr<CaseArchive> archive;
  try {
    archive = std::make_shared<CaseArchive>(ctx.queue.case_dir(c->id), root);
  } catch (const std::exception&) {
    problem(res, 404, "not-found", "the case has no folder", "case " + std::to_string(c->id));
    return;
  }
  res.status = 200;
  res.set_header("Content-Disposition", "attachment; filename=\"" + root + ".tar.gz\"");
  res.set_header("Cache-Control", "no-store");
  auto pending = std::make_shared<std::string>();
  res.set_chunked_content_provider("application/gzip", [archive, pending](std::size_t, httplib::DataSink& sink) {
    pending->clear();
    if (!archive->next(*pending)) {
      sink.done();
      return true;
    }
    return pending->empty() || sink.write(pending->data(), pending->size());
  });
}

void get_layout(ApiContext& ctx, const Request& req, Response& res) {
  auto c = find_case(ctx, req, res);
  if (!c) return;
  std::optional<std::int64_t> step;
  std::optional<double> t;
  if (!int_param(req, res, "step", 0, INT64_MAX, step)) return;
  if (!num_param(req, res, "t", t)) return;
  const Layout l = ctx.store.layout(c->id, step, t);
  json ranks = json::array();
  int dim = 0;
  for (const auto& r : l.ranks) {
    json b = nullptr;
    if (r.dim > 0) {
      dim = std::max(dim, r.dim);
      json lo = json::array(), hi = json::array();
      for (std::size_t k = 0; k < static_cast<std::size_t>(r.dim); ++k) {
        lo.push_back(r.bmin[k]);
        hi.push_back(r.bmax[k]);
      }
      b = {{"min", lo}, {"max", hi}};
    }
    ranks.push_back({{"rank", r.rank}, {"bounds", b}, {"n_fluid", r.n_fluid}, {"n_total", r.n_total()}});
  }
  send_json(res, 200,
            {{"id", c->id},
             {"state", to_string(c->state)},
             {"step", l.found ? json(l.step) : json(nullptr)},
             {"t", l.found ? json(l.t) : json(nullptr)},
             {"dim", dim},
             {"ranks", ranks}});
}

void list_artifacts(ApiContext& ctx, const Request& req, Response& res) {
  auto c = find_case(ctx, req, res);
  if (!c) return;
  json items = json::array();
  const auto dir = ctx.queue.case_dir(c->id);
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (!safe_artifact_name(name) || name.ends_with(".tmp")) continue;
    names.push_back(name);
  }
  std::sort(names.begin(), names.end());
  for (const auto& name : names) {
    struct stat st {};
    // Only regular files with one link: a hard link may be a file from outside the folder.
    if (::lstat((dir / name).c_str(), &st) != 0 || !S_ISREG(st.st_mode) || st.st_nlink != 1) continue;
    items.push_back({{"name", name},
                     {"size", static_cast<std::int64_t>(st.st_size)},
                     {"kind", artifact_kind(name)},
                     {"href", case_path(c->id) + "/artifacts/" + name}});
  }
  send_json(res, 200, {{"id", c->id}, {"items", items}});
}

void get_artifact(ApiContext& ctx, const Request& req, Response& res) {
  auto c = find_case(ctx, req, res);
  if (!c) return;
  const std::string name = req.matches[2];
  if (!safe_artifact_name(name)) {
    problem(res, 400, "invalid-artifact-name", "invalid artifact name",
            "artifact names are plain file names listed by /artifacts (no '/', no '..')");
    return;
  }
  const auto dir = ctx.queue.case_dir(c->id);
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd < 0) {
    problem(res, 404, "not-found", "no such artifact", name);
    return;
  }
  // O_NOFOLLOW: a symbolic link is refused, never followed out of the case folder.
  const int fd = ::openat(dfd, name.c_str(), O_RDONLY | O_NOFOLLOW | O_CLOEXEC | O_NONBLOCK);
  const int open_errno = errno;
  ::close(dfd);
  struct stat st {};
  if (fd < 0) {
    if (open_errno == ELOOP)
      problem(res, 403, "artifact-refused", "artifact refused", "links are not served");
    else
      problem(res, 404, "not-found", "no such artifact", name);
    return;
  }
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    problem(res, 403, "artifact-refused", "artifact refused", "only regular files are served");
    return;
  }
  // The engine writes each file once under one name; a second link is someone else's file
  // (a hard link in the case folder to a file outside it is as good as a symbolic one).
  if (st.st_nlink != 1) {
    ::close(fd);
    problem(res, 403, "artifact-refused", "artifact refused", "hard-linked files are not served");
    return;
  }
  auto file = std::make_shared<int>(fd);
  const auto size = static_cast<std::size_t>(st.st_size);
  // The Range header applies here only (the pre-routing handler set it aside); httplib has
  // already answered 416 to one it cannot parse.
  httplib::Ranges ranges;
  if (req.has_header("Range") && httplib::detail::parse_range_header(req.get_header_value("Range"), ranges))
    const_cast<Request&>(req).ranges = std::move(ranges);
  res.status = req.ranges.empty() ? 200 : 206;
  if (artifact_kind(name) == "snapshot" || content_type_for(name) == "application/octet-stream")
    res.set_header("Content-Disposition", "attachment; filename=\"" + name + "\"");
  res.set_content_provider(
      size, content_type_for(name),
      [file](std::size_t offset, std::size_t length, httplib::DataSink& sink) {
        char buf[64 * 1024];
        const std::size_t want = std::min(length, sizeof buf);
        const ssize_t n = ::pread(*file, buf, want, static_cast<off_t>(offset));
        if (n <= 0) return false;
        return sink.write(buf, static_cast<std::size_t>(n));
      },
      [file](bool) { ::close(*file); });
}

// Whether the request accepts a content coding (a token in Accept-Encoding, not refused by q=0).
bool accepts_coding(const Request& req, const std::string& coding) {
  std::stringstream list(req.get_header_value("Accept-Encoding"));
  for (std::string item; std::getline(list, item, ',');) {
    const auto semi = item.find(';');
    std::string name = trim(item.substr(0, semi));
    std::transform(name.begin(), name.end(), name.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (name != coding) continue;
    if (semi == std::string::npos) return true;
    std::string q = trim(item.substr(semi + 1));
    q.erase(std::remove(q.begin(), q.end(), ' '), q.end());
    return !(q.rfind("q=0", 0) == 0 && q.find_first_of("123456789", 3) == std::string::npos);
  }
  return false;
}

// A page file: build.mjs compressed each asset once beside itself (NAME.br, NAME.gz), so the
// stored file is sent as it is (a content provider: httplib compresses no provider's body; the
// 1.1 MB ECharts bundle took 3-5 s of brotli per request before). Names with a content hash
// (app-<16 hex>.js) never change and are cached for a year; index.html is revalidated by its
// ETag (size and modification time, as nginx forms it, per coding), answered 304 when unchanged.
void send_static(const Request& req, Response& res, const std::filesystem::path& file,
                 const std::string& type) {
  std::string coding;
  std::filesystem::path chosen = file;
  for (const char* c : {"br", "gzip"}) {
    const auto alt = file.string() + (std::string(c) == "br" ? ".br" : ".gz");
    if (accepts_coding(req, c) && std::filesystem::is_regular_file(alt)) {
      coding = c;
      chosen = alt;
      break;
    }
  }
  const int fd = ::open(chosen.c_str(), O_RDONLY | O_CLOEXEC);
  struct stat st {};
  if (fd < 0 || ::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    if (fd >= 0) ::close(fd);
    problem(res, 404, "page-not-built", "the web page is not built",
            "no " + file.filename().string() + "; run `npm ci && npm run build` in service/web");
    return;
  }
  const std::string name = file.filename().string();
  static const std::regex hashed(R"(.*-[0-9a-f]{16}\.[a-z]+)");
  const bool immutable = std::regex_match(name, hashed);
  std::ostringstream tag;
  tag << '"' << std::hex << st.st_size << '-' << st.st_mtim.tv_sec << '.' << st.st_mtim.tv_nsec
      << (coding.empty() ? "" : "-") << coding << '"';
  const std::string etag = tag.str();
  res.set_header("ETag", etag);
  res.set_header("Vary", "Accept-Encoding");
  res.set_header("Cache-Control", immutable ? "public, max-age=31536000, immutable" : "no-cache");
  res.set_header("X-Content-Type-Options", "nosniff");
  res.set_header("Content-Security-Policy",
                 "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
                 "img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; "
                 "base-uri 'none'; frame-ancestors 'none'");
  const std::string inm = req.get_header_value("If-None-Match");
  if (!inm.empty() && (inm == "*" || inm.find(etag) != std::string::npos)) {
    ::close(fd);
    res.status = 304;
    return;
  }
  if (!coding.empty()) res.set_header("Content-Encoding", coding);
  res.status = 200;
  auto shared = std::make_shared<int>(fd);
  res.set_content_provider(
      static_cast<std::size_t>(st.st_size), type,
      [shared](std::size_t offset, std::size_t length, httplib::DataSink& sink) {
        char buf[64 * 1024];
        const ssize_t n = ::pread(*shared, buf, std::min(length, sizeof buf), static_cast<off_t>(offset));
        if (n <= 0) return false;
        return sink.write(buf, static_cast<std::size_t>(n));
      },
      [shared](bool) { ::close(*shared); });
}

std::string static_type(const std::string& name) {
  auto ends = [&](const std::string& s) {
    return name.size() >= s.size() && name.compare(name.size() - s.size(), s.size(), s) == 0;
  };
  if (ends(".js") || ends(".mjs")) return "text/javascript; charset=utf-8";
  if (ends(".css")) return "text/css; charset=utf-8";
  if (ends(".json")) return "application/json";
  if (ends(".html")) return "text/html; charset=utf-8";
  if (ends(".png")) return "image/png";
  if (ends(".svg")) return "image/svg+xml";
  return "application/octet-stream";
}

}  // namespace

void register_web(httplib::Server& srv, const std::filesystem::path& web_dir) {
  // The page holds no data, so it is served without the token; every /api/v1 call it makes
  // sends the bearer token the user typed in. /cases/{id} is the same page (client routing).
  auto index = [web_dir](const Request& req, Response& res) {
    send_static(req, res, web_dir / "index.html", "text/html; charset=utf-8");
  };
  srv.Get("/", index);
  srv.Get(R"(/cases/(\d+))", index);
  srv.Get("/compare", index);
  srv.Get(R"(/assets/([A-Za-z0-9][A-Za-z0-9._-]{0,200}))", [web_dir](const Request& req, Response& res) {
    const std::string name = req.matches[1];
    if (name.find("..") != std::string::npos) {
      problem(res, 404, "not-found", "not found");
      return;
    }
    send_static(req, res, web_dir / "assets" / name, static_type(name));
  });
}

json case_json(const CaseRecord& c, bool full) {
  json j = {{"id", c.id},
            {"name", c.name},
            {"state", to_string(c.state)},
            {"reason", c.reason},
            {"exit_code", opt(c.exit_code)},
            {"ranks", c.ranks},
            {"progress", progress_of(c)},
            {"sim_time", opt(c.last_t)},
            {"time_end", opt(c.time_end)},
            {"steps", c.steps},
            {"last_step", opt(c.last_step)},
            {"submitted_at", c.submitted_at},
            {"started_at", opt(c.started_at)},
            {"ended_at", opt(c.ended_at)},
            {"cancel_requested", c.cancel_requested},
            {"slurm_job_id", opt(c.slurm_job_id)},
            {"href", case_path(c.id)}};
  if (full) {
    j["pgid"] = opt(c.pgid);
    j["slurm"] = c.slurm ? *c.slurm : json(nullptr);
    j["telemetry"] = {{"steps", c.steps},
                      {"rejected_lines", c.rejected_lines},
                      {"first_error", c.ingest_error}};
    j["summary"] = c.summary ? *c.summary : json(nullptr);
    j["stderr_tail"] = c.stderr_tail;
    const std::string base = case_path(c.id);
    j["links"] = {{"heatmap", base + "/heatmap"},   {"steps", base + "/steps"},
                  {"summary", base + "/summary"},   {"gauges", base + "/gauges"},
                  {"layout", base + "/layout"},     {"artifacts", base + "/artifacts"},
                  {"cancel", base + "/cancel"},     {"resume", base + "/resume"},
                  {"accuracy", base + "/accuracy"}, {"archive", base + "/archive"}};
  }
  return j;
}

void register_api(httplib::Server& srv, ApiContext& ctx) {
  srv.set_payload_max_length(ctx.config.max_body_bytes);

  srv.set_pre_routing_handler([&ctx](const Request& req, Response& res) {
    // cpp-httplib 0.11 cuts every answer to the request's Range, problem answers and JSON
    // included (a 404 came back as bytes 10-100 of itself): only an artifact's content is served
    // by range, and get_artifact reads the header again. (httplib owns the Request non-const.)
    const_cast<Request&>(req).ranges.clear();
    // Answered before the body is read: refused requests close their connection.
    auto refuse = [&req](Response&) {
      if (has_body(req)) HttpServer::close_after_response();
      return HandlerResponse::Handled;
    };
    const bool authorised = [&] {
      if (req.path.rfind("/api/v1/", 0) != 0 || req.path == "/api/v1/health") return true;
      const std::string auth = req.get_header_value("Authorization");
      const bool bearer = auth.size() > 7 && strncasecmp(auth.c_str(), "Bearer ", 7) == 0;
      return bearer && constant_time_equal(ctx.token, trim(auth.substr(7)));
    }();
    if (authorised) {
      // cpp-httplib would inflate gzip or brotli bodies without any size limit.
      const std::string coding = trim(req.get_header_value("Content-Encoding"));
      if (!coding.empty() && strcasecmp(coding.c_str(), "identity") != 0) {
        problem(res, 415, "unsupported-content-encoding", "unsupported Content-Encoding",
                "request bodies are accepted without a content coding (identity)");
        return refuse(res);
      }
      return HandlerResponse::Unhandled;
    }
    const std::string auth = req.get_header_value("Authorization");
    res.set_header("WWW-Authenticate", auth.empty()
                                           ? "Bearer realm=\"sph-service\""
                                           : "Bearer realm=\"sph-service\", error=\"invalid_token\"");
    problem(res, 401, "unauthorized", "missing or wrong bearer token",
            "send Authorization: Bearer <token> (the token file is printed at service start)");
    return refuse(res);
  });

  srv.set_error_handler(httplib::Server::HandlerWithResponse([&ctx](const Request& req, Response& res) {
    // An error answer is never cut to the request's Range: get_artifact set it, and cpp-httplib
    // answers 416 to a range it cannot satisfy, then would cut this problem body to that range
    // (tests/fuzz/crashes/api/range_unsatisfiable_cuts_problem).
    const_cast<Request&>(req).ranges.clear();
    if (!res.body.empty()) return HandlerResponse::Unhandled;  // our own problem answer
    // The transport's limits (http_server.hpp) surface as cpp-httplib's 400. A request the
    // transport could not read whole, or could not parse, leaves the stream at an unknown
    // place: the connection is closed after the answer (RFC 9112 §9.6), found by tests/fuzz api.
    if (HttpServer::read_failure() != HttpServer::ReadFailure::none || res.status == 400)
      HttpServer::close_after_response();
    switch (HttpServer::read_failure()) {
      case HttpServer::ReadFailure::header_too_large:
        problem(res, 431, "headers-too-large", "request headers too large",
                "the request line and headers are limited to 64 KiB");
        return HandlerResponse::Handled;
      case HttpServer::ReadFailure::body_too_large:
        problem(res, 413, "payload-too-large", "request body too large",
                "bodies are limited to " + std::to_string(ctx.config.max_body_bytes) + " bytes");
        return HandlerResponse::Handled;
      case HttpServer::ReadFailure::timed_out:
        problem(res, 408, "request-timeout", "request not received in time");
        return HandlerResponse::Handled;
      case HttpServer::ReadFailure::none: break;
    }
    switch (res.status) {
      case 404: problem(res, 404, "not-found", "not found"); break;
      case 413:
        problem(res, 413, "payload-too-large", "request body too large",
                "bodies are limited to " + std::to_string(ctx.config.max_body_bytes) + " bytes");
        break;
      case 400: problem(res, 400, "bad-request", "bad request"); break;
      default: problem(res, res.status, "error", "HTTP error " + std::to_string(res.status)); break;
    }
    return HandlerResponse::Handled;
  }));

  // The answer names a reference, never the error itself (it may hold server paths); the
  // error goes to the service's stderr under that reference.
  srv.set_exception_handler([](const Request& req, Response& res, std::exception_ptr ep) {
    static std::atomic<std::uint64_t> incidents{0};
    const std::uint64_t ref = ++incidents;
    std::string what = "unknown exception";
    try {
      if (ep) std::rethrow_exception(ep);
    } catch (const std::exception& e) {
      what = e.what();
    } catch (...) {
    }
    std::cerr << "sph-service: internal error #" << ref << " on " << printable(req.method, 16)
              << " " << printable(req.path, 200) << ": " << printable(what, 2000) << std::endl;
    problem(res, 500, "internal-error", "internal error",
            "the service logged this error as #" + std::to_string(ref));
    if (has_body(req)) HttpServer::close_after_response();
  });

  srv.Get("/api/v1/health", [&ctx](const Request&, Response& res) {
    // "degraded" while the database refuses writes (full disk, I/O error): runs go on, and
    // states it could not save are served from memory (store.unsaved_states).
    const StoreHealth h = ctx.store.health();
    const json store = {{"ok", h.ok},
                        {"failed_writes", h.failed_writes},
                        {"last_error", h.last_error.empty() ? json(nullptr) : json(h.last_error)},
                        {"last_error_at", h.last_error_at.empty() ? json(nullptr) : json(h.last_error_at)},
                        {"unsaved_states", h.unsaved_states}};
    send_json(res, 200, {{"status", h.ok ? "ok" : "degraded"}, {"service", "sph-service"},
                         {"version", SPH_SERVICE_VERSION}, {"store", store}});
  });

  // The body is read here, counted as it arrives: --max-body holds for chunked bodies too.
  srv.Post("/api/v1/cases",
           [&ctx](const Request& req, Response& res, const httplib::ContentReader& read) {
             if (!is_json_media_type(req.get_header_value("Content-Type"))) {
               problem(res, 415, "unsupported-media-type", "unsupported media type",
                       "send the case as Content-Type: application/json");
               if (has_body(req)) HttpServer::close_after_response();
               return;
             }
             std::string body;
             bool too_large = false;
             const bool ok = read([&](const char* data, std::size_t n) {
               if (n > ctx.config.max_body_bytes - body.size()) {
                 too_large = true;
                 return false;
               }
               body.append(data, n);
               return true;
             });
             if (!ok) {
               HttpServer::close_after_response();
               too_large = too_large || res.status == 413 ||
                           HttpServer::read_failure() == HttpServer::ReadFailure::body_too_large;
               if (too_large)
                 problem(res, 413, "payload-too-large", "request body too large",
                         "bodies are limited to " + std::to_string(ctx.config.max_body_bytes) + " bytes");
               else if (HttpServer::read_failure() == HttpServer::ReadFailure::timed_out)
                 problem(res, 408, "request-timeout", "request body not received in time");
               else
                 problem(res, 400, "unreadable-body", "request body could not be read",
                         "expected a body of Content-Length bytes or a well-formed chunked body");
               return;
             }
             submit_case(ctx, req, body, res);
           });

  srv.Get("/api/v1/cases", [&ctx](const Request& req, Response& res) {
    std::optional<CaseState> state;
    if (req.has_param("state")) {
      state = parse_state(req.get_param_value("state"));
      if (!state) {
        problem(res, 400, "invalid-parameter", "invalid query parameter",
                "state: expected queued, running, resuming, completed, failed, unstable, "
                "cancelled or interrupted");
        return;
      }
    }
    std::optional<std::int64_t> limit, after;
    if (!int_param(req, res, "limit", 1, 500, limit)) return;
    if (!int_param(req, res, "after", 0, INT64_MAX, after)) return;
    const int lim = static_cast<int>(limit.value_or(50));
    const auto cases = ctx.store.list_cases(state, lim, after.value_or(0));
    json items = json::array();
    for (const auto& c : cases) items.push_back(case_json(c, false));
    json next = nullptr;
    if (static_cast<int>(cases.size()) == lim) next = cases.back().id;
    send_json(res, 200, {{"items", items}, {"next_after", next}});
  });

  srv.Get(R"(/api/v1/cases/(\d+))", [&ctx](const Request& req, Response& res) {
    if (auto c = find_case(ctx, req, res)) send_json(res, 200, case_json(*c, true));
  });

  srv.Post(R"(/api/v1/cases/(\d+)/cancel)", [&ctx](const Request& req, Response& res) {
    auto c = find_case(ctx, req, res);
    if (!c) return;
    switch (ctx.queue.cancel(c->id)) {
      case CancelOutcome::not_found: problem(res, 404, "not-found", "no such case"); return;
      case CancelOutcome::already_finished:
        problem(res, 409, "already-finished", "the case has already finished",
                std::string("state: ") + to_string(c->state));
        return;
      case CancelOutcome::cancelled:
      case CancelOutcome::cancelling: break;
    }
    const auto now = ctx.store.get_case(c->id).value_or(*c);
    send_json(res, now.state == CaseState::cancelled ? 200 : 202, case_json(now, true));
  });

  // Relaunch a failed, cancelled or interrupted case from its last checkpoint (thin: RunQueue).
  srv.Post(R"(/api/v1/cases/(\d+)/resume)", [&ctx](const Request& req, Response& res) {
    auto c = find_case(ctx, req, res);
    if (!c) return;
    std::string detail;
    switch (ctx.queue.resume(c->id, &detail)) {
      case ResumeOutcome::not_found: problem(res, 404, "not-found", "no such case"); return;
      case ResumeOutcome::active: problem(res, 409, "case-active", "the case is active", detail); return;
      case ResumeOutcome::not_resumable: problem(res, 409, "not-resumable", "the case cannot be resumed", detail); return;
      case ResumeOutcome::no_checkpoint: problem(res, 409, "no-checkpoint", "the case has no checkpoint", detail); return;
      case ResumeOutcome::resuming: break;
    }
    send_json(res, 202, case_json(ctx.store.get_case(c->id).value_or(*c), true));
  });

  srv.Get(R"(/api/v1/cases/(\d+)/heatmap)", [&ctx](const Request& req, Response& res) { get_heatmap(ctx, req, res); });
  srv.Get(R"(/api/v1/cases/(\d+)/steps)", [&ctx](const Request& req, Response& res) { get_steps(ctx, req, res); });
  srv.Get(R"(/api/v1/cases/(\d+)/summary)", [&ctx](const Request& req, Response& res) { get_summary(ctx, req, res); });
  srv.Get(R"(/api/v1/cases/(\d+)/gauges)", [&ctx](const Request& req, Response& res) { get_gauges(ctx, req, res); });
  srv.Get(R"(/api/v1/cases/(\d+)/accuracy)", [&ctx](const Request& req, Response& res) { get_accuracy(ctx, req, res); });
  srv.Get(R"(/api/v1/cases/(\d+)/archive)", [&ctx](const Request& req, Response& res) { get_archive(ctx, req, res); });
  srv.Get(R"(/api/v1/cases/(\d+)/layout)", [&ctx](const Request& req, Response& res) { get_layout(ctx, req, res); });
  srv.Get(R"(/api/v1/cases/(\d+)/artifacts)", [&ctx](const Request& req, Response& res) { list_artifacts(ctx, req, res); });
  srv.Get(R"(/api/v1/cases/(\d+)/snapshots/([^/]+))", [&ctx](const Request& req, Response& res) { get_snapshot_view(ctx, req, res); });
  srv.Get(R"(/api/v1/cases/(\d+)/artifacts/(.+))", [&ctx](const Request& req, Response& res) { get_artifact(ctx, req, res); });
}

}  // namespace sph::service
