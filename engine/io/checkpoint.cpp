#include "io/checkpoint.hpp"

#include <cstring>
#include <fstream>
#include <sstream>

namespace sph::io {

namespace fs = std::filesystem;

namespace {

constexpr char kMagic[8] = {'S', 'P', 'H', 'C', 'K', 'P', 'T', '1'};
constexpr char kEndMagic[8] = {'S', 'P', 'H', 'C', 'K', 'E', 'N', 'D'};
constexpr std::size_t kHeaderBytes = 8 + 4 + 4 + 8 + 8;
constexpr std::size_t kTrailerBytes = 8 + 8;

template <class T>
void put(std::string& out, const T& v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof v);
}

template <class T>
T get(std::string_view in, std::size_t at) {
  T v;
  std::memcpy(&v, in.data() + at, sizeof v);
  return v;
}

}  // namespace

std::uint64_t fnv1a64(std::string_view bytes, std::uint64_t h) {
  for (const char c : bytes) {
    h ^= static_cast<unsigned char>(c);
    h *= 0x100000001b3ull;
  }
  return h;
}

std::string encode_checkpoint(const CheckpointData& d) {
  if (d.record_size <= 0 || d.records.size() % static_cast<std::size_t>(d.record_size) != 0)
    throw std::invalid_argument("checkpoint: records are not a whole number of rows");
  const std::string meta = d.meta.dump();
  std::string out;
  out.reserve(kHeaderBytes + meta.size() + d.records.size() * sizeof(double) + kTrailerBytes);
  out.append(kMagic, sizeof kMagic);
  put(out, checkpoint_format);
  put(out, static_cast<std::uint32_t>(d.record_size));
  put(out, static_cast<std::uint64_t>(d.rows()));
  put(out, static_cast<std::uint64_t>(meta.size()));
  out += meta;
  out.append(reinterpret_cast<const char*>(d.records.data()), d.records.size() * sizeof(double));
  put(out, fnv1a64(out));
  out.append(kEndMagic, sizeof kEndMagic);
  return out;
}

CheckpointData decode_checkpoint(std::string_view in, const std::string& what) {
  auto bad = [&](const std::string& why) { return CheckpointError(what + ": " + why); };
  if (in.size() < kHeaderBytes + kTrailerBytes) throw bad("truncated (" + std::to_string(in.size()) + " bytes)");
  if (std::memcmp(in.data(), kMagic, sizeof kMagic) != 0) throw bad("not an sph-engine checkpoint");
  const auto format = get<std::uint32_t>(in, 8);
  if (format != checkpoint_format)
    throw bad("format " + std::to_string(format) + ", this engine reads format " + std::to_string(checkpoint_format));
  const auto record_size = get<std::uint32_t>(in, 12);
  const auto rows = get<std::uint64_t>(in, 16);
  const auto meta_bytes = get<std::uint64_t>(in, 24);
  // Sizes from the header are checked against the file before they are used for anything.
  const std::uint64_t body = in.size() - kHeaderBytes - kTrailerBytes;
  if (record_size == 0 || meta_bytes > body || rows > (body - meta_bytes) / (record_size * sizeof(double)) ||
      meta_bytes + rows * record_size * sizeof(double) != body)
    throw bad("truncated or of the wrong size (" + std::to_string(in.size()) + " bytes for " + std::to_string(rows) +
              " rows)");
  const std::size_t sum_at = in.size() - kTrailerBytes;
  if (std::memcmp(in.data() + sum_at + 8, kEndMagic, sizeof kEndMagic) != 0) throw bad("no end marker (truncated)");
  if (get<std::uint64_t>(in, sum_at) != fnv1a64(in.substr(0, sum_at))) throw bad("checksum mismatch (corrupt)");
  CheckpointData d;
  try {
    d.meta = json::parse(in.substr(kHeaderBytes, meta_bytes));
  } catch (const json::exception& e) {
    throw bad(std::string("unreadable metadata: ") + e.what());
  }
  d.record_size = static_cast<int>(record_size);
  d.records.resize(rows * record_size);
  std::memcpy(d.records.data(), in.data() + kHeaderBytes + meta_bytes, d.records.size() * sizeof(double));
  return d;
}

std::string read_file_bytes(const fs::path& file) {
  std::ifstream f(file, std::ios::binary);
  if (!f) throw CheckpointError(file.string() + ": cannot open");
  std::ostringstream s;
  s << f.rdbuf();
  if (f.bad()) throw CheckpointError(file.string() + ": cannot read");
  return std::move(s).str();
}

json to_json(const CheckpointEntry& e) {
  return {{"step", e.step}, {"time", e.time}, {"file", e.file}, {"telemetry_bytes", e.telemetry_bytes},
          {"gauges_bytes", e.gauges_bytes}};
}

CheckpointEntry entry_from_json(const json& j) {
  try {
    CheckpointEntry e;
    e.step = j.at("step").get<std::int64_t>();
    e.time = j.at("time").get<double>();
    e.file = j.at("file").get<std::string>();
    e.telemetry_bytes = j.at("telemetry_bytes").get<std::uint64_t>();
    e.gauges_bytes = j.at("gauges_bytes").get<std::uint64_t>();
    // Only a plain file name inside the checkpoints folder.
    if (e.file.empty() || e.file.find('/') != std::string::npos || e.file[0] == '.')
      throw CheckpointError("bad file name '" + e.file + "'");
    return e;
  } catch (const json::exception& ex) {
    throw CheckpointError(std::string("latest.json: ") + ex.what());
  }
}

void write_latest(const fs::path& dir, const CheckpointEntry& current, const std::optional<CheckpointEntry>& previous) {
  json j = to_json(current);
  j["format"] = checkpoint_format;
  j["previous"] = previous ? to_json(*previous) : json(nullptr);
  write_file_durable(dir / "latest.json", j.dump(2) + "\n");
}

void prune_checkpoints(const fs::path& dir, const std::vector<std::string>& keep) {
  std::error_code ec;
  for (const auto& de : fs::directory_iterator(dir, ec)) {
    const std::string name = de.path().filename().string();
    const bool ours = (name.rfind("ckpt_", 0) == 0 && name.size() > 4 &&
                       (name.ends_with(".bin") || name.ends_with(".bin.tmp"))) ||
                      name == "latest.json.tmp";
    if (!ours) continue;
    bool kept = false;
    for (const auto& k : keep) kept = kept || k == name;
    if (!kept) fs::remove(de.path(), ec);
  }
}

LoadedCheckpoint load_latest_checkpoint(const fs::path& run_dir) {
  const fs::path dir = run_dir / "checkpoints";
  const fs::path latest = dir / "latest.json";
  if (!fs::exists(latest)) throw CheckpointError("no checkpoint in " + dir.string() + " (latest.json is missing)");
  json index;
  try {
    index = json::parse(read_file_bytes(latest));
  } catch (const json::exception& e) {
    throw CheckpointError(latest.string() + ": unreadable: " + e.what());
  }
  std::vector<CheckpointEntry> candidates;
  candidates.push_back(entry_from_json(index));
  if (index.contains("previous") && index["previous"].is_object()) candidates.push_back(entry_from_json(index["previous"]));
  LoadedCheckpoint out;
  for (const auto& c : candidates) {
    const fs::path file = dir / c.file;
    try {
      out.data = decode_checkpoint(read_file_bytes(file), file.string());
      const auto step = out.data.meta.at("step").get<std::int64_t>();
      if (step != c.step)
        throw CheckpointError(file.string() + ": holds step " + std::to_string(step) + ", latest.json says " +
                              std::to_string(c.step));
      out.entry = c;
      return out;
    } catch (const CheckpointError& e) {
      out.skipped.push_back(e.what());
    } catch (const json::exception& e) {
      out.skipped.push_back(file.string() + ": bad metadata: " + e.what());
    }
  }
  std::string msg = "no usable checkpoint in " + dir.string() + ":";
  for (const auto& s : out.skipped) msg += "\n  " + s;
  throw CheckpointError(msg);
}

json checkpoint_fingerprint(const json& resolved) {
  json f = resolved;
  for (const char* k : {"output", "telemetry", "load_balance", "decomposition", "description", "name",
                        "accuracy_target", "target"})
    f.erase(k);
  if (f.contains("time") && f["time"].is_object()) f["time"].erase("end");
  return f;
}

namespace {

void diff(const json& a, const json& b, const std::string& path, std::vector<CaseProblem>& out) {
  if (a.is_object() && b.is_object()) {
    for (auto it = a.begin(); it != a.end(); ++it) {
      const std::string p = path + "/" + it.key();
      if (!b.contains(it.key())) out.push_back({p, "the checkpoint was written with " + it.value().dump() + ", the case has none"});
      else diff(it.value(), b[it.key()], p, out);
    }
    for (auto it = b.begin(); it != b.end(); ++it)
      if (!a.contains(it.key()))
        out.push_back({path + "/" + it.key(), "the checkpoint was written without it, the case has " + it.value().dump()});
    return;
  }
  if (a.is_array() && b.is_array() && a.size() == b.size()) {
    for (std::size_t k = 0; k < a.size(); ++k) diff(a[k], b[k], path + "/" + std::to_string(k), out);
    return;
  }
  if (a != b) out.push_back({path, "the checkpoint was written with " + a.dump() + ", the case has " + b.dump()});
}

}  // namespace

std::vector<CaseProblem> fingerprint_mismatch(const json& saved, const json& now) {
  std::vector<CaseProblem> out;
  diff(saved, now, "", out);
  return out;
}

}  // namespace sph::io
