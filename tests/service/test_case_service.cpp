// CaseService without HTTP: a real Store in a temporary folder and a RunQueue that is never
// started (so a created case stays queued), driven as POST /api/v1/cases's handler drives it.
#include <gtest/gtest.h>

#include "case_service.hpp"
#include "support.hpp"

namespace {

using namespace svc_test;
using sph::service::CaseService;
using sph::service::RunnerConfig;
using sph::service::ServiceConfig;
using sph::service::Store;

struct Fixture {
  TempDir dir;
  Store store{dir.path / "sph.db"};
  ServiceConfig config;
  sph::service::RunQueue queue;
  CaseService cases;
  static RunnerConfig runner(const fs::path& data) {
    RunnerConfig r;
    r.data_dir = data;
    r.max_ranks = 4;
    return r;
  }
  Fixture() : queue(store, runner(dir.path)), cases(store, queue, config) {}
  sph::service::SubmitOutcome submit(const json& body, std::optional<std::string> key = std::nullopt) {
    return cases.submit(body.dump(), key);
  }
};

std::vector<std::string> paths(const sph::service::SubmitOutcome& o) {
  std::vector<std::string> out;
  if (o.problem.errors.is_array())
    for (const auto& e : o.problem.errors) out.push_back(e.at("path").get<std::string>());
  return out;
}

TEST(CaseService, CreatesAQueuedCaseAndItsFolder) {
  Fixture f;
  const auto out = f.submit({{"name", "a"}, {"ranks", 2}, {"case", tiny_case()}});
  ASSERT_TRUE(out.accepted) << out.problem.title;
  EXPECT_EQ(out.accepted->status, 201);
  EXPECT_FALSE(out.accepted->replayed);
  const auto rec = f.store.get_case(out.accepted->id);
  ASSERT_TRUE(rec);
  EXPECT_EQ(rec->state, sph::service::CaseState::queued);
  EXPECT_EQ(rec->ranks, 2);
  ASSERT_TRUE(rec->time_end);
  EXPECT_DOUBLE_EQ(*rec->time_end, 0.05);
  EXPECT_TRUE(fs::exists(f.queue.case_dir(out.accepted->id) / "case.json"));
  EXPECT_EQ(json::parse(out.accepted->body).at("href"), sph::service::case_path(out.accepted->id));
}

TEST(CaseService, RefusesNamingEachFieldAndCreatesNothing) {
  Fixture f;
  auto out = f.submit({{"ranks", 0}, {"colour", "red"}, {"overrides", {{"time..end", 1}}}});
  ASSERT_FALSE(out.accepted);
  EXPECT_EQ(out.problem.status, 400);
  EXPECT_EQ(out.problem.slug, "invalid-request");
  EXPECT_EQ(paths(out), (std::vector<std::string>{"/colour", "/overrides/time..end", "/ranks", "/case"}));
  out = f.submit({{"case", tiny_case()}, {"ranks", 5}});
  ASSERT_FALSE(out.accepted);
  EXPECT_EQ(paths(out), std::vector<std::string>{"/ranks"});  // over the rank budget of 4
  EXPECT_TRUE(f.store.list_cases(std::nullopt, 10, 0).empty());
}

TEST(CaseService, AProblemAtAnOverriddenValueIsReportedAtTheOverride) {
  Fixture f;
  auto c = tiny_case();
  c["physics"]["alpha"] = -1;  // in the case file: reported there
  const auto out = f.submit({{"case", c}, {"overrides", {{"time.end", -2}}}});
  ASSERT_FALSE(out.accepted);
  EXPECT_EQ(out.problem.slug, "invalid-case");
  const auto p = paths(out);
  EXPECT_NE(std::find(p.begin(), p.end(), "/overrides/time.end"), p.end()) << out.problem.errors.dump();
  EXPECT_NE(std::find(p.begin(), p.end(), "/case/physics/alpha"), p.end()) << out.problem.errors.dump();
  EXPECT_EQ(std::find(p.begin(), p.end(), "/case/time/end"), p.end()) << out.problem.errors.dump();
}

TEST(CaseService, AnIdempotencyKeyReplaysTheFirstAnswerAndRefusesAnotherBody) {
  Fixture f;
  const json body = {{"name", "once"}, {"case", tiny_case()}};
  const auto first = f.submit(body, "key-1");
  ASSERT_TRUE(first.accepted);
  const auto again = f.submit(body, "key-1");
  ASSERT_TRUE(again.accepted);
  EXPECT_TRUE(again.accepted->replayed);
  EXPECT_EQ(again.accepted->id, first.accepted->id);
  EXPECT_EQ(again.accepted->body, first.accepted->body);
  const auto other = f.submit({{"name", "twice"}, {"case", tiny_case()}}, "key-1");
  ASSERT_FALSE(other.accepted);
  EXPECT_EQ(other.problem.status, 422);
  EXPECT_EQ(other.problem.slug, "idempotency-key-reused");
  const auto bad = f.submit(body, std::string("has space"));
  ASSERT_FALSE(bad.accepted);
  EXPECT_EQ(bad.problem.slug, "invalid-idempotency-key");
  EXPECT_EQ(f.store.list_cases(std::nullopt, 10, 0).size(), 1u);
}

TEST(CaseService, MalformedJsonIsRefusedWithoutAFieldList) {
  Fixture f;
  const auto out = f.cases.submit("{\"case\": ", std::nullopt);
  ASSERT_FALSE(out.accepted);
  EXPECT_EQ(out.problem.slug, "malformed-json");
  EXPECT_TRUE(out.problem.errors.is_null());
}

}  // namespace
