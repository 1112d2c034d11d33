// Restart checkpoints: the file format, durable (atomic) writes, the OUT/checkpoints/latest.json
// index and the choice of the checkpoint to restart from. No MPI here: the run gathers the state
// to rank 0, which encodes and writes it; a restart decodes the same bytes on every rank.
//
// A checkpoint file (ckpt_SSSSSSSSSS.bin, S the step) is, in native byte order (little-endian
// here; the magic catches a foreign one):
//   "SPHCKPT1"  u32 format  u32 record_size  u64 n_records  u64 meta_bytes
//   meta (JSON text)  n_records * record_size doubles (row = global id of the fluid particle)
//   u64 FNV-1a-64 of every byte before it  "SPHCKEND"
// so a truncated or altered file is recognised (size, checksum, end magic) and never half-read.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "io/case.hpp"
#include "io/files.hpp"  // write_file_durable, fsync_path: the durable write

namespace sph::io {

// A checkpoint that cannot be used (missing, truncated, corrupt, or from another case's layout).
struct CheckpointError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct CheckpointData {
  json meta;                     // step, time, case fingerprint, output schedule, counters (see run.cpp)
  int record_size = 0;           // doubles per particle
  std::vector<double> records;   // n * record_size, row = global id
  std::size_t rows() const { return record_size > 0 ? records.size() / static_cast<std::size_t>(record_size) : 0; }
};

inline constexpr std::uint32_t checkpoint_format = 1;

std::string encode_checkpoint(const CheckpointData& data);
// Throws CheckpointError naming `what` (the file) and what is wrong with it.
CheckpointData decode_checkpoint(std::string_view bytes, const std::string& what);

// FNV-1a, 64 bit.
std::uint64_t fnv1a64(std::string_view bytes, std::uint64_t h = 0xcbf29ce484222325ull);

std::string read_file_bytes(const std::filesystem::path& file);

// One entry of latest.json: a complete checkpoint and the byte sizes of OUT/telemetry.ndjson and
// OUT/gauges.csv when it was taken (after flushing them).
struct CheckpointEntry {
  std::int64_t step = 0;
  double time = 0;
  std::string file;  // name inside OUT/checkpoints/
  std::uint64_t telemetry_bytes = 0, gauges_bytes = 0;
};
json to_json(const CheckpointEntry& e);
CheckpointEntry entry_from_json(const json& j);  // throws CheckpointError

// OUT/checkpoints/latest.json: {"step", "time", "file", "telemetry_bytes", "gauges_bytes",
// "format", "previous": {the same keys} | null}, written durably.
void write_latest(const std::filesystem::path& checkpoint_dir, const CheckpointEntry& current,
                  const std::optional<CheckpointEntry>& previous);

// Remove every ckpt_*.bin and *.tmp in the folder but the named files (the last two checkpoints).
void prune_checkpoints(const std::filesystem::path& checkpoint_dir, const std::vector<std::string>& keep);

struct LoadedCheckpoint {
  CheckpointEntry entry;
  CheckpointData data;
  std::vector<std::string> skipped;  // why a newer checkpoint was not used (empty: the newest was)
};
// The newest usable checkpoint of a run folder: the one latest.json names, else its previous one
// when the newest is truncated or corrupt. Throws CheckpointError listing what was tried.
LoadedCheckpoint load_latest_checkpoint(const std::filesystem::path& run_dir);

// The part of a resolved case that fixes the particles and their physics: everything but the
// keys a restart may change (time.end, output, telemetry, load_balance, decomposition,
// description, name, accuracy_target).
json checkpoint_fingerprint(const json& resolved_case);
// Differences between the fingerprint a checkpoint was written with and the case's, each named
// by its JSON path ("/particle_spacing: the checkpoint was written with 0.02, the case has 0.01").
std::vector<CaseProblem> fingerprint_mismatch(const json& saved, const json& now);

}  // namespace sph::io
