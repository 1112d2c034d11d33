# sph::case  - case parsing, validation, overrides (JSON only; also linked by the service), and the
#              small pieces both programs share: the durable file write, exact numbers as text
add_library(sph_case io/case.cpp io/resources.cpp io/files.cpp io/text.cpp)
add_library(sph::case ALIAS sph_case)
target_include_directories(sph_case PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sph_case PUBLIC nlohmann_json::nlohmann_json PRIVATE sph_warnings)
target_compile_features(sph_case PUBLIC cxx_std_20)

# sph::io - HDF5 snapshots, XDMF, gauges, summary
add_library(sph_io io/snapshot.cpp io/checkpoint.cpp)
add_library(sph::io ALIAS sph_io)
target_include_directories(sph_io PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sph_io PUBLIC sph_case MPI::MPI_CXX PkgConfig::HDF5P PRIVATE sph_warnings)

# sph::engine - particles, kernels, cell list, physics, solver (no MPI in core/physics)
# app/: run.cpp conducts the step loop; each output has its own writer, as LAMMPS keeps Output,
# Thermo and Dump apart; comm/collectives.cpp holds the run's collectives, balance/ the balancer.
# physics/: the solver split along its seams (store, neighbour lists, walls, passes, integrator).
add_library(sph_engine physics/solver.cpp physics/particle_store.cpp physics/neighbours.cpp physics/walls.cpp
  physics/passes.cpp physics/integrator.cpp physics/solver_solids.cpp physics/solids.cpp physics/rigid_body.cpp
  physics/waves.cpp physics/case_warnings.cpp comm/exchange.cpp
  comm/collectives.cpp balance/load_balance.cpp
  app/run.cpp app/gauge_output.cpp app/snapshot_output.cpp app/telemetry_output.cpp app/summary.cpp app/checkpoints.cpp)
add_library(sph::engine ALIAS sph_engine)
target_include_directories(sph_engine PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sph_engine PUBLIC sph_io sph_case Eigen3::Eigen MPI::MPI_CXX OpenMP::OpenMP_CXX PRIVATE sph_warnings)

# -Wconversion on every engine target (core is header-only and compiled through them), as on the
# service's: a narrowing conversion is written as a cast, so the reader sees it.
target_compile_options(sph_case PRIVATE -Wconversion)
target_compile_options(sph_io PRIVATE -Wconversion)
target_compile_options(sph_engine PRIVATE -Wconversion)

add_executable(sph-engine app/main.cpp)
target_link_libraries(sph-engine PRIVATE sph_engine sph_warnings CLI11::CLI11)
target_compile_options(sph-engine PRIVATE -Wconversion)
target_compile_definitions(sph-engine PRIVATE SPH_VERSION="${PROJECT_VERSION}")
