// sph-service benchmark (not a test): telemetry ingest rate and heat-map latency on synthetic
// telemetry, through the same code paths the service uses.
//
//   sph-service-bench [--ranks 200] [--steps 50000] [--parse-steps 2000] [--dir DIR]
//
// 1. ingest from ndjson: `parse-steps` lines in the engine's format are written to a file and
//    tailed into the store by CaseIngest (read + JSON parse + batched insert): rank-rows/s.
// 2. store-only ingest: the case is filled up to `steps` steps from in-memory samples.
// 3. heat map: a 500-bin sph_time map over all ranks × steps, by Store::heatmap and over HTTP
//    (GET /api/v1/cases/{id}/heatmap?bins=500 on a real server): best and median of 7.
// Targets (issue 5): ingest >= 200,000 rank-rows/s; the 500-bin map over 200 x 50,000 < 300 ms.
#include <httplib.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include "config.hpp"
#include "ingest.hpp"
#include "service.hpp"
#include "store.hpp"

namespace fs = std::filesystem;
using namespace sph::service;
using Clock = std::chrono::steady_clock;

namespace {

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

StepSample sample(std::int64_t step, int ranks, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  StepSample s;
  s.step = step;
  s.t = 1e-4 * static_cast<double>(step);
  s.dt = 1e-4;
  s.wall_time = 0.01 + 0.001 * u(rng);
  s.ranks.resize(static_cast<std::size_t>(ranks));
  for (int r = 0; r < ranks; ++r) {
    RankSample& x = s.ranks[static_cast<std::size_t>(r)];
    x.rank = r;
    x.sph_time = 0.004 + 0.001 * u(rng);
    x.sph_cpu = 0.95 * x.sph_time;
    x.comm_time = 0.0006 * u(rng);
    x.lb_time = 1e-5;
    x.n_fluid = 10000 + static_cast<std::int64_t>(100 * u(rng));
    x.n_wall = 2100;
    x.n_interp = 2100;
    x.n_halo = 480;
    x.dim = 2;
    x.bmin = {0.1 * r, 0, 0};
    x.bmax = {0.1 * r + 0.1, 3.0, 0};
  }
  return s;
}

std::string ndjson_line(const StepSample& s) {
  std::string out;
  out.reserve(64 + 260 * s.ranks.size());
  char buf[512];
  std::snprintf(buf, sizeof buf, "{\"step\": %lld, \"t\": %.9g, \"dt\": %.9g, \"wall_time\": %.9g, \"ranks\": [",
                static_cast<long long>(s.step), s.t, s.dt, s.wall_time);
  out += buf;
  for (std::size_t i = 0; i < s.ranks.size(); ++i) {
    const RankSample& r = s.ranks[i];
    std::snprintf(buf, sizeof buf,
                  "%s{\"rank\": %d, \"sph_time\": %.9g, \"sph_cpu\": %.9g, \"comm_time\": %.9g, "
                  "\"lb_time\": %.9g, \"n_fluid\": %lld, \"n_wall\": %lld, \"n_interp\": %lld, "
                  "\"n_halo\": %lld, \"bounds\": {\"min\": [%.6g, %.6g], \"max\": [%.6g, %.6g]}}",
                  i ? ", " : "", r.rank, r.sph_time, r.sph_cpu, r.comm_time, r.lb_time,
                  static_cast<long long>(r.n_fluid), static_cast<long long>(r.n_wall),
                  static_cast<long long>(r.n_interp), static_cast<long long>(r.n_halo), r.bmin[0],
                  r.bmin[1], r.bmax[0], r.bmax[1]);
    out += buf;
  }
  out += "]}\n";
  return out;
}

std::int64_t new_case(Store& store, int ranks) {
  NewCase nc;
  nc.name = "bench";
  nc.ranks = ranks;
  nc.time_end = 5.0;
  nc.case_doc = nlohmann::json::object();
  return store.create_case(nc, [](std::int64_t, const nlohmann::json&) {},
                           [](std::int64_t id) { return std::to_string(id); })
      .id;
}

}  // namespace

int main(int argc, char** argv) {
  int ranks = 200;
  std::int64_t steps = 50000, parse_steps = 2000;
  fs::path dir;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--ranks") ranks = std::stoi(argv[i + 1]);
    else if (a == "--steps") steps = std::stoll(argv[i + 1]);
    else if (a == "--parse-steps") parse_steps = std::stoll(argv[i + 1]);
    else if (a == "--dir") dir = argv[i + 1];
    else {
      std::cerr << "unknown option " << a << "\n";
      return 2;
    }
  }
  parse_steps = std::min(parse_steps, steps);
  const bool own_dir = dir.empty();
  if (own_dir) {
    std::string tmpl = (fs::temp_directory_path() / "sph-service-bench-XXXXXX").string();
    if (!::mkdtemp(tmpl.data())) return 1;
    dir = tmpl;
  }
  fs::create_directories(dir / "data" / "cases");
  std::mt19937 rng(12345);
  std::cout << "sph-service-bench: " << ranks << " ranks x " << steps << " steps in " << dir << "\n";

  ServiceConfig cfg;
  cfg.host = "127.0.0.1";
  cfg.port = 0;
  cfg.data_dir = dir / "data";
  cfg.max_ranks = ranks;
  cfg.engine = "/bin/true";
  cfg.mpirun = "/bin/true";
  Service service(cfg);
  Store& store = service.store();

  // 1. ndjson -> CaseIngest -> store.
  {
    const auto id = new_case(store, ranks);
    const auto file = dir / "telemetry.ndjson";
    {
      std::ofstream out(file, std::ios::binary);
      for (std::int64_t s = 0; s < parse_steps; ++s) out << ndjson_line(sample(s, ranks, rng));
    }
    const auto bytes = fs::file_size(file);
    CaseIngest ingest(store, id, ranks, file);
    const auto t0 = Clock::now();
    const auto stored = ingest.poll();
    const double dt = seconds_since(t0);
    const double rows = static_cast<double>(stored) * ranks;
    std::printf("ingest ndjson (read+parse+store): %lld steps, %.0f rank-rows, %.1f MB in %.3f s: %.0f rank-rows/s\n",
                static_cast<long long>(stored), rows, static_cast<double>(bytes) / 1e6, dt, rows / dt);
  }

  // 2. the big case, from in-memory samples in batches of 100 steps.
  const auto id = new_case(store, ranks);
  {
    const std::int64_t batch = 100;
    std::vector<StepSample> buf;
    double store_s = 0;
    for (std::int64_t s = 0; s < steps; s += batch) {
      buf.clear();
      for (std::int64_t k = s; k < std::min(steps, s + batch); ++k) buf.push_back(sample(k, ranks, rng));
      const auto t0 = Clock::now();
      store.append_telemetry(id, ranks, buf);
      store_s += seconds_since(t0);
    }
    const double rows = static_cast<double>(steps) * ranks;
    std::printf("ingest store-only: %.0f rank-rows in %.2f s: %.0f rank-rows/s\n", rows, store_s,
                rows / store_s);
    std::printf("database: %.1f MB\n",
                static_cast<double>(fs::file_size(dir / "data" / "service.db") +
                                    (fs::exists(dir / "data" / "service.db-wal")
                                         ? fs::file_size(dir / "data" / "service.db-wal")
                                         : 0)) / 1e6);
  }

  // 3. heat map.
  auto stats = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return std::pair{v.front(), v[v.size() / 2]};
  };
  {
    std::vector<double> times;
    Heatmap h;
    for (int i = 0; i < 7; ++i) {
      RangeQuery q;
      q.bins = 500;
      const auto t0 = Clock::now();
      h = store.heatmap(id, Metric::sph_time, q);
      times.push_back(1e3 * seconds_since(t0));
    }
    auto [best, median] = stats(times);
    std::printf("heatmap Store::heatmap 500 bins x %d ranks over %lld steps: first %.1f ms, best %.1f ms, median %.1f ms\n",
                h.ranks, static_cast<long long>(h.steps_in_range), times.front(), best, median);
    times.clear();
    for (int i = 0; i < 7; ++i) {
      RangeQuery q;
      q.bins = 500;
      q.agg = Agg::max;
      const auto t0 = Clock::now();
      h = store.heatmap(id, Metric::n_total, q);
      times.push_back(1e3 * seconds_since(t0));
    }
    std::tie(best, median) = stats(times);
    std::printf("heatmap Store::heatmap agg=max n_total: best %.1f ms, median %.1f ms\n", best, median);
  }
  {
    const int port = service.start();
    httplib::Client c("127.0.0.1", port);
    c.set_bearer_token_auth(service.token().c_str());
    c.set_read_timeout(60, 0);
    const std::string path = "/api/v1/cases/" + std::to_string(id) + "/heatmap?metric=sph_time&bins=500";
    std::vector<double> times;
    std::size_t bytes = 0;
    for (int i = 0; i < 7; ++i) {
      const auto t0 = Clock::now();
      auto r = c.Get(path.c_str());
      times.push_back(1e3 * seconds_since(t0));
      if (!r || r->status != 200) {
        std::cerr << "HTTP heatmap failed\n";
        return 1;
      }
      bytes = r->body.size();
    }
    auto [best, median] = stats(times);
    std::printf("heatmap over HTTP (query + JSON + transfer, %.1f MB): best %.1f ms, median %.1f ms\n",
                static_cast<double>(bytes) / 1e6, best, median);
    service.stop();
  }
  if (own_dir) fs::remove_all(dir);
  return 0;
}
