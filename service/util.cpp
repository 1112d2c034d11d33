#include "util.hpp"

#include "io/files.hpp"

#include <fcntl.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <system_error>

namespace sph::service {

std::string now_iso8601() {
  const auto now = std::chrono::system_clock::now();
  const auto ms =
      std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count();
  const std::time_t secs = static_cast<std::time_t>(ms / 1000);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900,
                tm.tm_mon + 1, tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec,
                static_cast<int>(ms % 1000));
  return buf;
}

std::optional<std::string> read_file(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::optional<std::string> read_file_nothrow(const std::filesystem::path& file, std::size_t limit) {
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return std::nullopt;
  std::string text;
  char buf[8192];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      ::close(fd);
      return std::nullopt;
    }
    if (n == 0 || text.size() + static_cast<std::size_t>(n) > limit) break;
    text.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  return text;
}

std::string read_file_tail(const std::filesystem::path& file, std::size_t max_bytes) {
  std::ifstream in(file, std::ios::binary | std::ios::ate);
  if (!in) return "";
  const auto size = static_cast<std::size_t>(in.tellg());
  const std::size_t start = size > max_bytes ? size - max_bytes : 0;
  in.seekg(static_cast<std::streamoff>(start));
  std::string out(size - start, '\0');
  in.read(out.data(), static_cast<std::streamsize>(out.size()));
  out.resize(static_cast<std::size_t>(in.gcount()));
  return out;
}

// The engine's durable write (io/files.hpp: also fsyncs the folder), the mode exactly `mode`.
void write_file_atomic(const std::filesystem::path& file, std::string_view content, unsigned mode) {
  io::write_file_durable(file, content, mode);
}

std::string random_hex(std::size_t n_bytes) {
  std::string raw(n_bytes, '\0');
  std::size_t got = 0;
  while (got < n_bytes) {
    const ssize_t n = ::getrandom(raw.data() + got, n_bytes - got, 0);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw std::system_error(errno, std::generic_category(), "getrandom");
    }
    got += static_cast<std::size_t>(n);
  }
  static const char* digits = "0123456789abcdef";
  std::string hex;
  hex.reserve(2 * n_bytes);
  for (unsigned char c : raw) {
    hex.push_back(digits[c >> 4]);
    hex.push_back(digits[c & 15]);
  }
  return hex;
}

bool constant_time_equal(std::string_view expected, std::string_view given) {
  // Loop over the expected length only, so the time depends on neither content; the length
  // difference is folded into the result instead of returning early.
  unsigned diff = expected.size() == given.size() ? 0u : 1u;
  for (std::size_t i = 0; i < expected.size(); ++i) {
    const unsigned char g = i < given.size() ? static_cast<unsigned char>(given[i]) : 0;
    diff |= static_cast<unsigned>(static_cast<unsigned char>(expected[i]) ^ g);
  }
  volatile unsigned sink = diff;
  return sink == 0 && !expected.empty();
}

namespace {

using json = nlohmann::json;

// The DOM builder of json::parse, refusing (stopping the parse) past the limits.
class LimitedDomSax : public nlohmann::detail::json_sax_dom_parser<json> {
 public:
  LimitedDomSax(json& root, const JsonLimits& limits, JsonParseResult& out)
      : json_sax_dom_parser(root, false), limits_(limits), out_(out) {}

  bool start_object(std::size_t n) { return enter() && json_sax_dom_parser::start_object(n); }
  bool start_array(std::size_t n) { return enter() && json_sax_dom_parser::start_array(n); }
  bool end_object() {
    --depth_;
    return json_sax_dom_parser::end_object();
  }
  bool end_array() {
    --depth_;
    return json_sax_dom_parser::end_array();
  }
  bool key(std::string& k) {
    if (k.size() > limits_.max_key_bytes) {
      out_.slug = "json-key-too-long";
      out_.detail = "an object key of " + std::to_string(k.size()) + " bytes (\"" + printable(k, 40) +
                    "\"); keys are limited to " + std::to_string(limits_.max_key_bytes) + " bytes";
      return false;
    }
    return json_sax_dom_parser::key(k);
  }
  bool parse_error(std::size_t position, const std::string&, const nlohmann::detail::exception& ex) {
    out_.slug = "malformed-json";
    // ex.what() quotes the last token read: a 5,000-digit number or invalid UTF-8.
    out_.detail = printable(ex.what(), 300);
    if (out_.detail.find("position") == std::string::npos)
      out_.detail += " (at byte " + std::to_string(position) + ")";
    return false;
  }

 private:
  bool enter() {
    if (++depth_ > limits_.max_depth) {
      out_.slug = "json-too-deep";
      out_.detail = "nesting deeper than " + std::to_string(limits_.max_depth) +
                    " levels of objects and arrays";
      return false;
    }
    return true;
  }
  const JsonLimits& limits_;
  JsonParseResult& out_;
  int depth_ = 0;
};

}  // namespace

JsonParseResult parse_json_limited(std::string_view text, const JsonLimits& limits) {
  JsonParseResult out;
  try {
    json root;
    LimitedDomSax sax(root, limits, out);
    const bool ok = json::sax_parse(text.begin(), text.end(), &sax);
    if (ok && out.slug.empty()) {
      out.value = std::move(root);
    } else if (out.slug.empty()) {
      out.slug = "malformed-json";
      out.detail = "the body is not one JSON value";
    }
  } catch (const std::exception& e) {  // allocation failure; the parser reports the rest
    out.value.reset();
    out.slug = "malformed-json";
    out.detail = printable(e.what(), 300);
  }
  return out;
}

std::string printable(std::string_view s, std::size_t max_chars) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (unsigned char c : s) {
    if (out.size() >= max_chars) {
      out += "...";
      break;
    }
    if (c >= 0x20 && c < 0x7f) {
      out.push_back(static_cast<char>(c));
    } else {
      out += "\\x";
      out.push_back(digits[c >> 4]);
      out.push_back(digits[c & 15]);
    }
  }
  return out;
}

std::string trim(std::string_view s) {
  const auto ws = " \t\r\n\v\f";
  const auto a = s.find_first_not_of(ws);
  if (a == std::string_view::npos) return "";
  const auto b = s.find_last_not_of(ws);
  return std::string(s.substr(a, b - a + 1));
}

}  // namespace sph::service
