# Service tests (ctest label `service`): a real sph-service on a free loopback port, a real
# SQLite file in a temporary folder, and real mpirun starting tests/service/fake_engine.sh
# (ServiceE2E.RealEngine uses the real sph-engine when it runs).
# Variables from tests/CMakeLists.txt: SPH_MPIRUN (a list), SPH_ENGINE, SPH_SHARED.
add_executable(sph-service-tests
  test_store.cpp
  test_api.cpp
  test_runs.cpp
  test_restart.cpp
  test_real_engine.cpp
  test_config.cpp
  test_lifecycle.cpp
  test_hostile.cpp
  test_accuracy.cpp
  test_archive.cpp
  test_case_service.cpp)
target_link_libraries(sph-service-tests PRIVATE sph_service GTest::gtest GTest::gtest_main sph_warnings)
list(GET SPH_MPIRUN 0 SPH_MPIRUN_PROGRAM)
target_compile_definitions(sph-service-tests PRIVATE
  SPH_TEST_MPIRUN="${SPH_MPIRUN_PROGRAM}"
  SPH_TEST_FAKE_ENGINE="${CMAKE_CURRENT_SOURCE_DIR}/fake_engine.sh"
  SPH_TEST_ENGINE="${SPH_ENGINE}"
  SPH_TEST_SERVICE_BIN="$<TARGET_FILE:sph-service>"
  SPH_TEST_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(sph-service-tests sph-service)
gtest_discover_tests(sph-service-tests
  PROPERTIES LABELS service TIMEOUT 120 SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]"
  DISCOVERY_TIMEOUT 60)

# Benchmark (not a test): ingest rate and heat-map latency on synthetic telemetry.
add_executable(sph-service-bench ${PROJECT_SOURCE_DIR}/tests/bench/service_bench.cpp)
target_link_libraries(sph-service-bench PRIVATE sph_service sph_warnings)

# Benchmark (not a test): HTTP pollers and slow clients, old transport against HttpServer.
add_executable(sph-http-load ${PROJECT_SOURCE_DIR}/tests/bench/http_load.cpp)
target_link_libraries(sph-http-load PRIVATE sph_service sph_warnings)
