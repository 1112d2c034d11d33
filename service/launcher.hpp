// Process launch without a shell: an argv vector, a fixed environment, the child in its own
// session (so its own process group; Open MPI puts each rank in a group of its own but the
// ranks stay in mpirun's session, which is how every engine process is found again),
// stdout/stderr to files. TERM goes to the group (mpirun forwards it to the ranks); KILL
// goes to every process of the session.
#pragma once

#include <sys/types.h>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace sph::service {

struct LaunchSpec {
  std::vector<std::string> argv;  // argv[0]: absolute path of the program
  std::vector<std::string> env;   // "KEY=VALUE"; nothing else is inherited
  std::filesystem::path cwd;
  std::filesystem::path stdout_file, stderr_file;  // created or truncated, mode 0644
};

struct Process;
// Called in the parent after fork and before the child may exec: the child waits at a gate
// until it returns. The service stores the process ids here, so no engine ever runs that a
// restart could not find: if the service dies (or the hook throws) before the gate opens, the
// child sees the gate's pipe close and exits without running the program.
using BeforeExec = std::function<void(const Process&)>;

struct Process {
  pid_t pid = -1;
  pid_t pgid = -1;  // == pid == session id
  std::int64_t start_ticks = 0;  // /proc/PID/stat starttime, to recognise the process later
};

// Starts the program; throws std::runtime_error when fork or exec fails (exec errors are
// reported back from the child through a close-on-exec pipe).
Process launch(const LaunchSpec& spec, const BeforeExec& before_exec = {});

// How a child ended: exit code, or the signal that killed it.
struct ExitStatus {
  bool exited = false;  // true: `code` is the exit code; false: killed by `signal`
  int code = 0;
  int signal = 0;
  std::string describe() const;
};

// The exit status of child `pid` if it has ended, without reaping it (the pid stays reserved,
// so its process group and session cannot be reused while we clean up).
std::optional<ExitStatus> peek_exit(pid_t pid);
// Reaps child `pid` (blocking).
ExitStatus reap(pid_t pid);

// kill(-pgid, sig); false when no process was signalled.
bool signal_group(pid_t pgid, int sig);
// Live (non-zombie) processes whose session id is `sid`.
std::vector<pid_t> session_members(pid_t sid);
// Sends `sig` to each of them; returns how many were signalled.
int signal_session(pid_t sid, int sig);

// starttime (clock ticks since boot) of a process, std::nullopt when it does not exist.
std::optional<std::int64_t> process_start_ticks(pid_t pid);
// Whether the process exists and has ended (a zombie: its parent has not reaped it; an orphan
// whose parent died waits for init to do it, which in a container may be never).
bool is_zombie(pid_t pid);
// The kernel's boot id ("" when unreadable): distinguishes pids recorded before a reboot.
std::string boot_id();

// First executable named `name` on PATH (`name` itself when it contains '/').
std::optional<std::filesystem::path> find_on_path(const std::string& name);

}  // namespace sph::service
