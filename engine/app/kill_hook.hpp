// Test hook SPH_TEST_KILL=step:S[@R] | checkpoint:K[@R]: rank R (default 0) kills itself with
// SIGKILL at the top of the step loop after step S, or in the middle of the K-th checkpoint this
// process writes (rank 0: with half of ckpt_S.bin.tmp written), as a `kill -9` then would.
#pragma once

#include <cstdlib>
#include <stdexcept>
#include <string>

namespace sph {

struct KillHook {
  enum Kind { none, at_step, in_checkpoint };
  Kind kind = none;
  long long at = -1;  // the step S, or the checkpoint's number K
  int rank = 0;

  // From the environment; throws std::invalid_argument for a value it cannot read.
  static KillHook from_env() {
    KillHook h;
    const char* k = std::getenv("SPH_TEST_KILL");
    if (!k || !*k) return h;
    const std::string v = k;
    const auto colon = v.find(':'), at = v.find('@');
    const std::string where = v.substr(0, colon);
    h.kind = where == "step" ? at_step : where == "checkpoint" ? in_checkpoint : none;
    if (h.kind == none || colon == std::string::npos) throw std::invalid_argument("SPH_TEST_KILL: " + v);
    h.at = std::stoll(v.substr(colon + 1, at == std::string::npos ? std::string::npos : at - colon - 1));
    if (at != std::string::npos) h.rank = std::stoi(v.substr(at + 1));
    return h;
  }
};

}  // namespace sph
