#include "io/text.hpp"

#include <charconv>

namespace sph::io {

std::string exact_double(double v) {
  char buf[32];  // the longest shortest form is 24 characters ("-2.2250738585072014e-308")
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, res.ptr);
}

}  // namespace sph::io
