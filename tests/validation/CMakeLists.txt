# Tests that run the sph-engine binary: command-line behaviour (label unit) and validation
# against independent references (label validation).
add_executable(sph-engine-tests engine_runs_test.cpp)
target_link_libraries(sph-engine-tests PRIVATE GTest::gtest_main nlohmann_json::nlohmann_json sph_warnings)
target_compile_features(sph-engine-tests PRIVATE cxx_std_20)
target_compile_definitions(sph-engine-tests PRIVATE
  SPH_ENGINE_PATH="$<TARGET_FILE:sph-engine>"
  SPH_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  SPH_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
add_dependencies(sph-engine-tests sph-engine)
gtest_discover_tests(sph-engine-tests TEST_FILTER "Cli*" PROPERTIES LABELS unit TIMEOUT 120)
gtest_discover_tests(sph-engine-tests TEST_FILTER "Validation*" PROPERTIES LABELS validation TIMEOUT 600)
