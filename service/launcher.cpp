#include "launcher.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

#include <charconv>
#include <cerrno>
#include <cstring>
#include <stdexcept>

#include "util.hpp"

namespace sph::service {
namespace {

struct StatFields {
  char state = '?';
  pid_t session = -1;
  std::int64_t start_ticks = 0;
};

std::optional<StatFields> read_stat(pid_t pid) {
  char path[64];
  std::snprintf(path, sizeof path, "/proc/%d/stat", static_cast<int>(pid));
  const auto text = read_file_nothrow(path, 1u << 16);
  if (!text) return std::nullopt;
  // comm is in parentheses and may contain spaces and ')': parse after the last ')'.
  const auto close = text->rfind(')');
  if (close == std::string::npos) return std::nullopt;
  // Fields after comm: 3 state, 4 ppid, 5 pgrp, 6 session, ..., 22 starttime.
  const char* p = text->c_str() + close + 1;
  const char* end = text->c_str() + text->size();
  auto next_field = [&]() -> std::string_view {
    while (p < end && *p == ' ') ++p;
    const char* b = p;
    while (p < end && *p != ' ' && *p != '\n') ++p;
    return {b, static_cast<std::size_t>(p - b)};
  };
  auto to_i64 = [](std::string_view f, std::int64_t& out) {
    auto [q, ec] = std::from_chars(f.data(), f.data() + f.size(), out);
    return ec == std::errc() && q == f.data() + f.size() && !f.empty();
  };
  StatFields f;
  const std::string_view state = next_field();
  if (state.size() != 1) return std::nullopt;
  f.state = state[0];
  std::int64_t session = 0, start = 0, skip = 0;
  for (int field = 4; field <= 22; ++field) {
    const std::string_view v = next_field();
    std::int64_t& dst = field == 6 ? session : field == 22 ? start : skip;
    if (!to_i64(v, dst)) return std::nullopt;
  }
  f.session = static_cast<pid_t>(session);
  f.start_ticks = start;
  return f;
}

ExitStatus from_wait_status(int status) {
  ExitStatus s;
  if (WIFEXITED(status)) {
    s.exited = true;
    s.code = WEXITSTATUS(status);
  } else if (WIFSIGNALED(status)) {
    s.signal = WTERMSIG(status);
  }
  return s;
}

}  // namespace

std::string ExitStatus::describe() const {
  if (exited) return "exit code " + std::to_string(code);
  const char* name = strsignal(signal);
  return "killed by signal " + std::to_string(signal) + (name ? std::string(" (") + name + ")" : "");
}

Process launch(const LaunchSpec& spec, const BeforeExec& before_exec) {
  if (spec.argv.empty()) throw std::invalid_argument("launch: empty argv");
  // Everything the child needs is prepared before fork: after fork in a threaded program only
  // async-signal-safe calls are allowed.
  std::vector<char*> argv, envp;
  for (const auto& a : spec.argv) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  for (const auto& e : spec.env) envp.push_back(const_cast<char*>(e.c_str()));
  envp.push_back(nullptr);
  const int out_fd = ::open(spec.stdout_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  const int err_fd = ::open(spec.stderr_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  const int null_fd = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
  // pipe_fds: the exec error back to the parent (closed by a successful exec);
  // gate: the parent's go (one byte) to the child, or EOF when the parent is gone.
  int pipe_fds[2] = {-1, -1}, gate[2] = {-1, -1};
  auto close_all = [&] {
    for (int fd : {out_fd, err_fd, null_fd, pipe_fds[0], pipe_fds[1], gate[0], gate[1]})
      if (fd >= 0) ::close(fd);
  };
  if (out_fd < 0 || err_fd < 0 || null_fd < 0 || ::pipe2(pipe_fds, O_CLOEXEC) != 0 ||
      ::pipe2(gate, O_CLOEXEC) != 0) {
    const int err = errno;
    close_all();
    throw std::runtime_error(std::string("launch: cannot open log files: ") + std::strerror(err));
  }
  const char* cwd = spec.cwd.c_str();
  const pid_t pid = ::fork();
  if (pid < 0) {
    const int err = errno;
    close_all();
    throw std::runtime_error(std::string("launch: fork failed: ") + std::strerror(err));
  }
  if (pid == 0) {
    // Child: own session (new process group), clean signal state, fds 0-2, the error pipe at
    // 3 and the gate at 4, every other descriptor closed (another thread's child must not hold
    // our gate's write end open, nor we its), then wait at the gate, then exec.
    ::setsid();
    sigset_t none;
    sigemptyset(&none);
    ::sigprocmask(SIG_SETMASK, &none, nullptr);
    for (int sig = 1; sig < NSIG; ++sig) ::signal(sig, SIG_DFL);
    ::dup2(null_fd, 0);
    ::dup2(out_fd, 1);
    ::dup2(err_fd, 2);
    // Move the two pipe ends above every fd we dup onto, then into 3 and 4.
    const int err_w = ::fcntl(pipe_fds[1], F_DUPFD_CLOEXEC, 10);
    const int gate_r = ::fcntl(gate[0], F_DUPFD_CLOEXEC, 10);
    ::dup3(err_w, 3, O_CLOEXEC);
    ::dup3(gate_r, 4, O_CLOEXEC);
    if (::syscall(SYS_close_range, 5U, ~0U, 0U) != 0) {
      const long max_fd = ::sysconf(_SC_OPEN_MAX);
      for (int fd = 5; fd < (max_fd > 0 ? max_fd : 4096); ++fd) ::close(fd);
    }
    char go = 0;
    ssize_t got;
    do {
      got = ::read(4, &go, 1);
    } while (got < 0 && errno == EINTR);
    if (got != 1) ::_exit(125);  // the parent is gone or refused: never run unrecorded
    int err = 0;
    if (*cwd && ::chdir(cwd) != 0) err = errno;
    if (err == 0) {
      ::execve(argv[0], argv.data(), envp.data());
      err = errno;
    }
    [[maybe_unused]] ssize_t w = ::write(3, &err, sizeof err);
    ::_exit(127);
  }
  ::close(pipe_fds[1]);
  pipe_fds[1] = -1;
  ::close(gate[0]);
  gate[0] = -1;
  Process p;
  p.pid = pid;
  p.pgid = pid;
  p.start_ticks = process_start_ticks(pid).value_or(0);
  if (before_exec) {
    try {
      before_exec(p);
    } catch (...) {
      close_all();  // the gate closes unopened: the child exits without exec
      int status = 0;
      while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
      }
      throw;
    }
  }
  const char go = 1;
  ssize_t w;
  do {
    w = ::write(gate[1], &go, 1);
  } while (w < 0 && errno == EINTR);
  ::close(gate[1]);
  gate[1] = -1;
  int child_err = 0;
  ssize_t n;
  do {
    n = ::read(pipe_fds[0], &child_err, sizeof child_err);
  } while (n < 0 && errno == EINTR);
  close_all();
  if (n > 0) {
    int status = 0;
    ::waitpid(pid, &status, 0);
    throw std::runtime_error("launch: cannot execute " + spec.argv[0] + ": " +
                             std::strerror(child_err));
  }
  return p;
}

std::optional<ExitStatus> peek_exit(pid_t pid) {
  siginfo_t info{};
  if (::waitid(P_PID, static_cast<id_t>(pid), &info, WEXITED | WNOHANG | WNOWAIT) != 0) {
    if (errno == ECHILD) return ExitStatus{true, 1, 0};  // already reaped elsewhere
    return std::nullopt;
  }
  if (info.si_pid == 0) return std::nullopt;
  ExitStatus s;
  if (info.si_code == CLD_EXITED) {
    s.exited = true;
    s.code = info.si_status;
  } else {
    s.signal = info.si_status;
  }
  return s;
}

ExitStatus reap(pid_t pid) {
  int status = 0;
  pid_t r;
  do {
    r = ::waitpid(pid, &status, 0);
  } while (r < 0 && errno == EINTR);
  if (r < 0) return ExitStatus{true, 1, 0};
  return from_wait_status(status);
}

bool signal_group(pid_t pgid, int sig) { return pgid > 1 && ::kill(-pgid, sig) == 0; }

std::vector<pid_t> session_members(pid_t sid) {
  std::vector<pid_t> out;
  if (sid <= 1) return out;
  DIR* d = ::opendir("/proc");
  if (!d) return out;
  const pid_t self = ::getpid();
  while (dirent* e = ::readdir(d)) {
    char* end = nullptr;
    const long v = std::strtol(e->d_name, &end, 10);
    if (!end || *end != '\0' || v <= 0) continue;
    const auto pid = static_cast<pid_t>(v);
    if (pid == self) continue;
    auto st = read_stat(pid);
    if (st && st->session == sid && st->state != 'Z' && st->state != 'X') out.push_back(pid);
  }
  ::closedir(d);
  return out;
}

int signal_session(pid_t sid, int sig) {
  int n = 0;
  for (pid_t pid : session_members(sid))
    if (::kill(pid, sig) == 0) ++n;
  return n;
}

std::optional<std::int64_t> process_start_ticks(pid_t pid) {
  auto st = read_stat(pid);
  if (!st) return std::nullopt;
  return st->start_ticks;
}

bool is_zombie(pid_t pid) {
  auto st = read_stat(pid);
  return st && (st->state == 'Z' || st->state == 'X');
}

std::string boot_id() {
  return trim(read_file_nothrow("/proc/sys/kernel/random/boot_id", 1u << 16).value_or(""));
}

std::optional<std::filesystem::path> find_on_path(const std::string& name) {
  if (name.find('/') != std::string::npos) {
    if (::access(name.c_str(), X_OK) == 0) return std::filesystem::absolute(name);
    return std::nullopt;
  }
  const char* path = std::getenv("PATH");
  std::string dirs = path ? path : "/usr/local/bin:/usr/bin:/bin";
  std::size_t pos = 0;
  while (pos <= dirs.size()) {
    const auto colon = dirs.find(':', pos);
    const std::string dir = dirs.substr(pos, colon == std::string::npos ? std::string::npos : colon - pos);
    if (!dir.empty()) {
      const auto cand = std::filesystem::path(dir) / name;
      if (::access(cand.c_str(), X_OK) == 0) return cand;
    }
    if (colon == std::string::npos) break;
    pos = colon + 1;
  }
  return std::nullopt;
}

}  // namespace sph::service
