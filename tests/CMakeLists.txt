# Unit tests: one executable, every tests/unit/*.cpp; each GoogleTest case becomes a ctest test.
file(GLOB SPH_UNIT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/*.cpp)
add_executable(sph-unit-tests ${SPH_UNIT_SOURCES})
target_link_libraries(sph-unit-tests PRIVATE sph_engine GTest::gtest sph_warnings)
target_compile_definitions(sph-unit-tests PRIVATE SPH_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
include(GoogleTest)
gtest_discover_tests(sph-unit-tests PROPERTIES LABELS unit DISCOVERY_TIMEOUT 60)

# mpirun as the tests call it: root and oversubscription are test-harness policy, not case input.
set(SPH_MPIRUN ${MPIEXEC_EXECUTABLE} --allow-run-as-root --oversubscribe)
set(SPH_ENGINE $<TARGET_FILE:sph-engine>)
set(SPH_SHARED ${PROJECT_SOURCE_DIR}/../shared)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/validation/CMakeLists.txt)
  add_subdirectory(validation)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/mpi/CMakeLists.txt)
  add_subdirectory(mpi)
endif()
if(TARGET sph-service AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/service/CMakeLists.txt)
  add_subdirectory(service)
endif()
