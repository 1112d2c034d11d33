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

# Stability where methods fail (CI-sized; the full study is tests/validation/study.py). Each runs
# the engine on short cases and asserts what the study measured, with the tolerances argued in
# the README. Needs Debian's python3-numpy and python3-h5py.
foreach(check delta_noise shifting_order dt_edge still_water_long impact_bounded impact_3d wall_profile wall_contact)
  add_test(NAME Validation.Stability.${check}
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/stability_checks.py $<TARGET_FILE:sph-engine> ${check}
                   ${CMAKE_CURRENT_BINARY_DIR}/stability_${check})
  set_tests_properties(Validation.Stability.${check} PROPERTIES LABELS validation TIMEOUT 600
    ENVIRONMENT "SPH_SHARED_DIR=${PROJECT_SOURCE_DIR}/../shared")
endforeach()

# Waves (issue 13): the analysis of tests/validation/waves.py on synthetic signals, the Stokes flume at
# a CI resolution (d/dx = 14, periods 5-6 after the ramp, 2 ranks), and the focused group with and without
# the plate (0.05 m, to 15 and 16 s, 2 ranks), judged against the README's figures.
foreach(check analysis flume focused)
  add_test(NAME Validation.Waves.${check}
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/wave_checks.py $<TARGET_FILE:sph-engine> ${check}
                   ${CMAKE_CURRENT_BINARY_DIR}/waves_${check})
  set_tests_properties(Validation.Waves.${check} PROPERTIES LABELS validation TIMEOUT 600
    ENVIRONMENT "SPH_MPIEXEC=${MPIEXEC_EXECUTABLE}")
endforeach()

# The falling wedge (issue 14): wedge_entry_2d as shipped, the first 25 ms on 2 ranks, against
# Zhao et al. (1996) (tests/validation/wedge_checks.py; the full study is tests/bench/wedge_study.sh).
add_test(NAME Validation.Wedge.entry
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/wedge_checks.py $<TARGET_FILE:sph-engine>
                 ${CMAKE_CURRENT_BINARY_DIR}/wedge_entry)
set_tests_properties(Validation.Wedge.entry PROPERTIES LABELS validation TIMEOUT 300
  ENVIRONMENT "SPH_MPIEXEC=${MPIEXEC_EXECUTABLE};SPH_SHARED_DIR=${PROJECT_SOURCE_DIR}/../shared")
