#include "case_service.hpp"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <sstream>
#include <utility>
#include <vector>

#include "io/case.hpp"
#include "sha256.hpp"
#include "slurm_launcher.hpp"
#include "util.hpp"

namespace sph::service {
namespace {

using json = nlohmann::json;

std::string dump_json(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

// A dotted override key: NAME(.PART)* with NAME = [A-Za-z_][A-Za-z0-9_]*, PART = [A-Za-z0-9_]+.
// (A hand check: std::regex_match recurses once per character.)
bool is_dotted_key(const std::string& key) {
  if (key.empty() || key.size() > 256) return false;
  auto word = [](unsigned char c) { return std::isalnum(c) || c == '_'; };
  if (!(std::isalpha(static_cast<unsigned char>(key[0])) || key[0] == '_')) return false;
  bool after_dot = false;
  for (unsigned char c : key) {
    if (c == '.') {
      if (after_dot) return false;
      after_dot = true;
    } else if (word(c)) {
      after_dot = false;
    } else {
      return false;
    }
  }
  return !after_dot;
}

SubmitOutcome refuse(int status, std::string slug, std::string title, std::string detail = "",
                     json errors = nullptr) {
  SubmitOutcome out;
  out.problem = {status, std::move(slug), std::move(title), std::move(detail), std::move(errors)};
  return out;
}

SubmitOutcome accept(int status, std::int64_t id, std::string body, bool replayed) {
  SubmitOutcome out;
  out.accepted = SubmitAccepted{status, id, std::move(body), replayed};
  return out;
}

SubmitOutcome key_reused() {
  return refuse(422, "idempotency-key-reused", "Idempotency-Key reused",
                "this key was first used with another request body");
}

// The JSON pointer of each override's dotted key ("time.end" -> "/time/end").
std::vector<std::pair<std::string, std::string>> override_pointers(const json& overrides) {
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& [key, value] : overrides.items()) {
    std::string pointer;
    std::stringstream segments(key);
    for (std::string seg; std::getline(segments, seg, '.');) {
      std::string esc;
      for (char ch : seg) esc += ch == '~' ? std::string("~0") : ch == '/' ? std::string("~1") : std::string(1, ch);
      pointer += "/" + esc;
    }
    out.emplace_back(pointer, key);
  }
  return out;
}

}  // namespace

std::string case_path(std::int64_t id) { return "/api/v1/cases/" + std::to_string(id); }

SubmitOutcome CaseService::submit(std::string_view text, const std::optional<std::string>& idempotency_key) {
  auto parsed = parse_json_limited(text);
  if (!parsed.value) {
    const char* title = parsed.slug == "json-too-deep"       ? "JSON nested too deep"
                        : parsed.slug == "json-key-too-long" ? "JSON object key too long"
                                                             : "malformed JSON";
    return refuse(400, parsed.slug, title, parsed.detail);
  }
  json body = std::move(*parsed.value);
  if (!body.is_object())
    return refuse(400, "invalid-request", "invalid request", "expected a JSON object",
                  json::array({{{"path", ""}, {"message", "expected an object"}}}));
  json errors = json::array();
  auto err = [&](const std::string& path, const std::string& msg) {
    errors.push_back({{"path", path}, {"message", msg}});
  };

  // The request's own keys.
  std::string name;
  int ranks = 1;
  SlurmOptions slurm_opts = config_.slurm;
  for (auto& [key, value] : body.items()) {
    if (key == "name") {
      if (!value.is_string())
        err("/name", "expected a string");
      else {
        name = value.get<std::string>();
        if (name.size() > 200) err("/name", "expected at most 200 characters");
        if (std::any_of(name.begin(), name.end(),
                        [](char ch) { return static_cast<unsigned char>(ch) < 0x20; }))
          err("/name", "control characters are not allowed");
      }
    } else if (key == "ranks") {
      if (!value.is_number_integer() || value.get<std::int64_t>() < 1)
        err("/ranks", "expected an integer >= 1");
      else if (config_.launcher == LauncherKind::slurm && value.get<std::int64_t>() > 1000000)
        err("/ranks", "expected at most 1000000");  // with Slurm its budget decides, at sbatch
      else if (config_.launcher == LauncherKind::mpirun && value.get<std::int64_t>() > queue_.config().max_ranks)
        err("/ranks", "asks for " + value.dump() + " ranks; the rank budget is " +
                          std::to_string(queue_.config().max_ranks));
      else
        ranks = value.get<int>();
    } else if (key == "slurm") {  // partition, account, time_limit (slurm_launcher.hpp)
      if (config_.launcher != LauncherKind::slurm)
        err("/slurm", "this service runs cases with mpirun; Slurm options need --launcher slurm");
      else
        for (const auto& [path, msg] : parse_slurm_request(value, config_.slurm, slurm_opts)) err(path, msg);
    } else if (key == "case") {
      if (!value.is_object()) err("/case", "expected a case object");
    } else if (key == "overrides") {
      if (!value.is_object()) {
        err("/overrides", "expected an object of dotted keys, e.g. {\"time.end\": 2.0}");
      } else {
        for (auto& [ok, ov] : value.items())
          if (!is_dotted_key(ok)) err("/overrides/" + ok, "expected a dotted key such as \"time.end\"");
      }
    } else {
      err("/" + key, "unknown key; expected name, case, ranks, overrides or slurm");
    }
  }
  if (!body.contains("case")) err("/case", "required");
  if (!errors.empty()) return refuse(400, "invalid-request", "invalid request", "", std::move(errors));

  // Idempotency: the same key and body replay the first answer; another body is a conflict.
  std::string key, hash;
  if (idempotency_key) {
    key = *idempotency_key;
    const bool ok = !key.empty() && key.size() <= 255 &&
                    std::all_of(key.begin(), key.end(), [](char ch) { return ch > 0x20 && ch < 0x7f; });
    if (!ok)
      return refuse(400, "invalid-idempotency-key", "invalid Idempotency-Key",
                    "expected 1 to 255 visible ASCII characters");
    hash = sha256_hex(dump_json(body));
    if (auto prior = store_.find_idempotent(key, hash)) {
      if (prior->kind == CreateResult::Kind::key_conflict) return key_reused();
      return accept(prior->status, prior->id, prior->body, true);
    }
  }

  // The case with its overrides, validated whole against this run (grid vs ranks, a fixed dt
  // vs its bound, the memory estimate vs the service's limit), so that nothing accepted fails
  // once it is queued.
  json doc = std::move(body["case"]);
  if (body.contains("overrides")) {
    for (auto& [ok, ov] : body["overrides"].items()) {
      try {
        sph::io::apply_override(doc, ok + "=" + dump_json(ov));
      } catch (const sph::io::CaseError& e) {
        for (const auto& p : e.problems()) err("/overrides/" + ok, p.message);
        if (e.problems().empty()) err("/overrides/" + ok, e.what());
      } catch (const std::exception& e) {
        err("/overrides/" + ok, e.what());
      }
    }
  }
  if (errors.empty()) {
    sph::io::ValidationLimits limits;
    limits.max_memory_bytes = config_.max_memory_bytes;
    limits.memory_limit_name = config_.max_memory_is_mem_available ? "MemAvailable when the service started"
                                                                   : "the service's --max-memory";
    // A problem at a value an override set is reported at that override (/overrides/time.end),
    // where the user wrote it, not at /case/time/end, which their case file does not hold.
    const auto overridden =
        body.contains("overrides") ? override_pointers(body["overrides"]) : decltype(override_pointers(body)){};
    for (const auto& p : sph::io::validate_case(doc, ranks, limits)) {
      std::string path = "/case" + p.path, message = p.message;
      for (const auto& [pointer, ok] : overridden)
        if (p.path == pointer || p.path.rfind(pointer + "/", 0) == 0) {
          if (p.path != pointer) message = "at " + p.path + ": " + message;
          path = "/overrides/" + ok;
          break;
        }
      err(path, message);
    }
  }
  if (!errors.empty()) return refuse(400, "invalid-case", "invalid case", "", std::move(errors));

  NewCase nc;
  nc.name = name;
  nc.ranks = ranks;
  if (auto t = doc.find("time"); t != doc.end() && t->is_object())
    if (auto e = t->find("end"); e != t->end() && e->is_number()) nc.time_end = e->get<double>();
  nc.case_doc = std::move(doc);
  nc.idempotency_key = key;
  nc.body_hash = hash;
  if (config_.launcher == LauncherKind::slurm) nc.slurm = slurm_opts.to_json();
  const auto result = store_.create_case(
      nc,
      [&](std::int64_t id, const json& d) {
        const auto dir = queue_.case_dir(id);
        std::filesystem::create_directories(dir);
        write_file_atomic(dir / "case.json", d.dump(2) + "\n");
      },
      [&](std::int64_t id) { return dump_json(json{{"id", id}, {"state", "queued"}, {"href", case_path(id)}}); });
  if (result.kind == CreateResult::Kind::key_conflict) return key_reused();
  queue_.wake();
  return accept(result.status, result.id, result.body, result.kind == CreateResult::Kind::replayed);
}

}  // namespace sph::service
