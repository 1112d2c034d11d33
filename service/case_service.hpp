// The case-submission use case, without HTTP: POST /api/v1/cases's handler parses the request's
// headers, calls CaseService::submit and answers what it returns; tests drive it directly.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "config.hpp"
#include "queue.hpp"
#include "store.hpp"

namespace sph::service {

// A refusal, answered as problem+json: `errors` is [{"path", "message"}], each path a JSON
// pointer into the request ("/case/time/end", "/overrides/time.end", "/ranks"), or null.
struct SubmitProblem {
  int status = 400;
  std::string slug, title, detail;
  nlohmann::json errors;  // null: none listed
};

// A case created (201) or an earlier answer replayed under the same Idempotency-Key.
struct SubmitAccepted {
  int status = 201;
  std::int64_t id = 0;
  std::string body;  // the JSON answer, as first given
  bool replayed = false;
};

struct SubmitOutcome {
  std::optional<SubmitAccepted> accepted;  // else `problem`
  SubmitProblem problem;
};

class CaseService {
 public:
  CaseService(Store& store, RunQueue& queue, const ServiceConfig& config)
      : store_(store), queue_(queue), config_(config) {}

  // The request body `text` (read whole within --max-body, its media type checked), and the
  // Idempotency-Key header when present: parses within JsonLimits, validates the request and
  // the case against this run (validate_case with the ranks and --max-memory; a problem at an
  // overridden value is reported at the override), honours the key, creates the case and
  // wakes the queue.
  SubmitOutcome submit(std::string_view text, const std::optional<std::string>& idempotency_key);

 private:
  Store& store_;
  RunQueue& queue_;
  const ServiceConfig& config_;
};

// The location of case `id` in the API.
std::string case_path(std::int64_t id);

}  // namespace sph::service
