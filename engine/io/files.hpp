// Durable file writes: the one definition of the atomic write for the engine (checkpoints,
// latest.json, summary.json, case.resolved.json, the XDMF index) and the service (case.json, the
// Slurm batch script). Plain POSIX, no MPI: the service links it through sph::case.
#pragma once

#include <filesystem>
#include <optional>
#include <string_view>

namespace sph::io {

// Writes `bytes` to `file` so that a crash at any moment leaves either the old file or the whole
// new one: write FILE.tmp, fsync it, rename it over FILE, fsync the folder. The file is created
// with mode 0644 less the umask, or with exactly `exact_mode` when given (fchmod, umask ignored).
// Throws std::runtime_error naming the step, the path and the errno text; FILE.tmp is removed
// when the write or the fsync fails.
void write_file_durable(const std::filesystem::path& file, std::string_view bytes,
                        std::optional<unsigned> exact_mode = std::nullopt);

// fsync an existing file (its data reaches the disk) or a folder (its entries do). Throws
// std::runtime_error as write_file_durable does.
void fsync_path(const std::filesystem::path& path);

}  // namespace sph::io
