// The one durable write (io/files.hpp) that the engine and the service share, and the one exact
// number format (io/text.hpp) of case messages and the XDMF index.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>

#include "io/files.hpp"
#include "io/text.hpp"

namespace {

namespace fs = std::filesystem;

struct Folder {
  fs::path path;
  Folder() {
    std::string tmpl = (fs::temp_directory_path() / "sph-files-test-XXXXXX").string();
    if (!::mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
    path = tmpl;
  }
  ~Folder() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

std::string read(const fs::path& f) {
  std::ifstream in(f, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

unsigned mode_of(const fs::path& f) {
  struct stat st {};
  ::stat(f.c_str(), &st);
  return static_cast<unsigned>(st.st_mode) & 07777u;
}

TEST(DurableWrite, ModesAndUmask) {
  Folder d;
  const mode_t old = ::umask(077);
  sph::io::write_file_durable(d.path / "default.txt", "a");    // 0644 less the umask
  sph::io::write_file_durable(d.path / "script.sh", "b", 0755);  // exactly (the Slurm batch script)
  ::umask(old);
  EXPECT_EQ(mode_of(d.path / "default.txt"), 0600u);
  EXPECT_EQ(mode_of(d.path / "script.sh"), 0755u);
  EXPECT_EQ(read(d.path / "script.sh"), "b");
}

TEST(DurableWrite, ReplacesWholeAndLeavesNoTemporary) {
  Folder d;
  const fs::path f = d.path / "index.xdmf";
  const std::string big(3u << 20, 'x');  // more than one write(2) may take
  sph::io::write_file_durable(f, big);
  sph::io::write_file_durable(f, "short");
  EXPECT_EQ(read(f), "short");
  EXPECT_FALSE(fs::exists(d.path / "index.xdmf.tmp"));
  sph::io::write_file_durable(f, "");
  EXPECT_EQ(read(f), "");
  sph::io::fsync_path(f);
  sph::io::fsync_path(d.path);
}

TEST(DurableWrite, FailuresNameTheStepAndThePath) {
  Folder d;
  const fs::path missing = d.path / "no" / "such" / "file.json";
  try {
    sph::io::write_file_durable(missing, "x");
    FAIL() << "no throw";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), "cannot create " + missing.string() + ".tmp: No such file or directory");
  }
  // A folder in the way of the rename: the old content stays, the temporary is the only trace.
  fs::create_directories(d.path / "taken" / "inner");
  EXPECT_THROW(sph::io::write_file_durable(d.path / "taken", "x"), std::runtime_error);
  EXPECT_TRUE(fs::is_directory(d.path / "taken" / "inner"));
  EXPECT_THROW(sph::io::fsync_path(missing), std::runtime_error);
}

TEST(ExactDouble, ShortestTextThatReadsBackExactly) {
  EXPECT_EQ(sph::io::exact_double(0.1), "0.1");
  EXPECT_EQ(sph::io::exact_double(2.0), "2");
  EXPECT_EQ(sph::io::exact_double(-0.0), "-0");
  EXPECT_EQ(sph::io::exact_double(1e300), "1e+300");
  EXPECT_EQ(sph::io::exact_double(0.1 + 0.2), "0.30000000000000004");
  EXPECT_EQ(sph::io::exact_double(-2.2250738585072014e-308), "-2.2250738585072014e-308");
  EXPECT_EQ(sph::io::exact_double(std::numeric_limits<double>::infinity()), "inf");
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 2000; ++k) {
    const double v = u(rng) * std::pow(10.0, static_cast<int>(rng() % 40) - 20);
    const std::string s = sph::io::exact_double(v);
    EXPECT_EQ(std::strtod(s.c_str(), nullptr), v) << s;
    EXPECT_LE(s.size(), 24u);
  }
}

}  // namespace
