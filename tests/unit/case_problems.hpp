// Shared by the unit tests of case validation: a problem at `path` whose message holds `words`.
#pragma once

#include <gtest/gtest.h>

#include <string>

#include "io/case.hpp"

namespace sph_test {

inline void expect_problem(const sph::io::json& doc, const std::string& path, const std::string& words) {
  const auto problems = sph::io::validate_case(doc);
  ASSERT_FALSE(problems.empty()) << doc.dump();
  bool found = false;
  for (const auto& p : problems) found = found || (p.path == path && p.message.find(words) != std::string::npos);
  EXPECT_TRUE(found) << "expected " << path << ": ..." << words << "..., got " << problems.front().path << ": "
                     << problems.front().message;
}

}  // namespace sph_test
