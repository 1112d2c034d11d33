// The study's accuracy metrics of one case, computed by the service from the case's gauges.csv
// and the scene's references (GET /api/v1/cases/{id}/accuracy). tests/validation/metrics.py is
// the reference implementation: every metric here is that file's, with its name, windows and
// scaling (front against Martin & Moyce 1952, wall pressure against Buchner 2002 and Marrone et
// al. 2011, the right-wall profile and run-up, still water), and a unit test holds the two
// within 1e-9 on the same files. metrics.py's particle-order metrics (from the final snapshot)
// are not computed here.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace sph::service {

// A table of numbers by column name: gauges.csv, or a reference CSV (its `#` comment lines
// skipped). Empty cells and "nan" read as NaN, as metrics.py reads them.
struct Table {
  std::vector<std::string> names;
  std::map<std::string, std::vector<double>> columns;
  std::size_t rows = 0;
  bool has(const std::string& name) const { return columns.count(name) != 0; }
  const std::vector<double>& at(const std::string& name) const { return columns.at(name); }
};

// Parses CSV text. `drop_torn_tail`: a last line without its newline is a row still being
// written (gauges.csv of a running case) and is left out. Throws std::runtime_error on a
// malformed header or a row whose cell count differs from the header's.
Table parse_csv(const std::string& text, bool drop_torn_tail);

// The reference files the metrics read, loaded once from a folder (../shared/reference).
struct References {
  Table martin_moyce;  // dambreak_front_martin_moyce_n2-2_table2.csv
  Table buchner;       // dambreak_pressure_buchner2002_P1_pysph.csv
  Table marrone_p1;    // dambreak_pressure_marrone2011_deltaSPH_P1.csv
  Table wedge_force;     // wedge_zhao1996_force_byeye.csv
  Table wedge_velocity;  // wedge_zhao1996_velocity_byeye.csv
  static const std::vector<std::string>& file_names();
};

// Reads the files from `dir`; throws std::runtime_error naming the file that is missing
// or unreadable (by its name, not its path).
References load_references(const std::filesystem::path& dir);

// The folder the service reads its references from: $SPH_SERVICE_REFERENCE_DIR when set, else
// the checkout's ../shared/reference (compiled in).
std::filesystem::path reference_dir();

// Every metric of metrics.py's run_metrics(run) except particle_order, for a resolved case and
// its gauges, as a JSON object (NaN as null). Metrics that the data do not reach yet (a run
// shorter than the windows) are absent, as there.
nlohmann::json accuracy_metrics(const nlohmann::json& resolved_case, const Table& gauges,
                                const References& refs);

// The curves those metrics compare, in the metrics' own scaling, for the page to draw: one
// {"name", "x", "y" (axis titles), "scale", "run": [[x, y], ...], "reference": {"label", "file",
// "points": [[x, y], ...]}} per comparison the case has (today: "front", d/H against t √(g/H),
// against Martin & Moyce 1952, n² = 2; for the falling wedge, a free body S of a case named
// wedge_entry*, "S_velocity" (downward, −S_v) and "S_force" (S_fy, N/m) against Zhao et al. 1996,
// whose force on the 0.2 m measuring section is divided by 0.2 m, as tests/validation/wedge.py
// does). A run of more than `max_points` rows is every k-th row
// (k the smallest that keeps it within max_points) and the last. NaN as null.
nlohmann::json accuracy_curves(const nlohmann::json& resolved_case, const Table& gauges,
                               const References& refs, std::size_t max_points = 2000);

}  // namespace sph::service
