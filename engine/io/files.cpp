#include "io/files.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <string>

namespace sph::io {

namespace fs = std::filesystem;

namespace {

[[noreturn]] void sys_fail(const std::string& what, const fs::path& p) {
  throw std::runtime_error(what + " " + p.string() + ": " + std::strerror(errno));
}

// Closes `fd`, removes `tmp` and throws for `what`, with the errno of the failed call.
[[noreturn]] void fail_and_remove(int fd, const fs::path& tmp, const std::string& what) {
  const int err = errno;
  ::close(fd);
  ::unlink(tmp.c_str());
  errno = err;
  sys_fail(what, tmp);
}

}  // namespace

void fsync_path(const fs::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) sys_fail("cannot open", path);
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  errno = err;
  if (rc != 0) sys_fail("cannot fsync", path);
}

void write_file_durable(const fs::path& file, std::string_view bytes, std::optional<unsigned> exact_mode) {
  const fs::path tmp = file.string() + ".tmp";
  const mode_t mode = static_cast<mode_t>(exact_mode.value_or(0644u));
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, mode);
  if (fd < 0) sys_fail("cannot create", tmp);
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) fail_and_remove(fd, tmp, "cannot write");
    done += static_cast<std::size_t>(n);
  }
  if (exact_mode && ::fchmod(fd, mode) != 0) fail_and_remove(fd, tmp, "cannot chmod");
  if (::fsync(fd) != 0) fail_and_remove(fd, tmp, "cannot fsync");
  if (::close(fd) != 0) sys_fail("cannot close", tmp);
  if (::rename(tmp.c_str(), file.c_str()) != 0) sys_fail("cannot rename onto", file);
  fsync_path(file.parent_path().empty() ? fs::path(".") : file.parent_path());
}

}  // namespace sph::io
