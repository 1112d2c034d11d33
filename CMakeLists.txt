cmake_minimum_required(VERSION 3.20)
project(sph VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

set(SPH_SANITIZE "" CACHE STRING "Sanitizers to build with, a list: address;undefined (tests/bench/sanitize.sh)")
option(SPH_WITH_SERVICE "Build the HTTP service" ON)
option(SPH_NATIVE "Tune for the build machine (-march=native): an HPC build runs where it is built" ON)

find_package(MPI REQUIRED COMPONENTS CXX)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(HDF5P REQUIRED IMPORTED_TARGET hdf5-openmpi)
find_package(GTest REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(CLI11 2.1 CONFIG REQUIRED)  # Debian libcli11-dev: the command-line parsers
find_package(OpenMP REQUIRED COMPONENTS CXX)  # libgomp, with gcc: threads inside a rank (--threads)

add_library(sph_warnings INTERFACE)
target_compile_options(sph_warnings INTERFACE -Wall -Wextra -Wshadow)
if(SPH_SANITIZE)
  list(JOIN SPH_SANITIZE "," _sph_sanitizers)  # "address;undefined" -> -fsanitize=address,undefined
  # A finding stops the program (no recovery), so a test that triggers one fails.
  target_compile_options(sph_warnings INTERFACE -fsanitize=${_sph_sanitizers} -fno-sanitize-recover=all
                         -fno-omit-frame-pointer)
  target_link_options(sph_warnings INTERFACE -fsanitize=${_sph_sanitizers})
endif()
if(SPH_NATIVE)
  target_compile_options(sph_warnings INTERFACE -march=native)
else()
  # The four-lane passes' vector types (engine/physics/lanes.hpp) are 256 bits wide; without AVX GCC
  # notes that their calling convention differs, which only inline functions ever see.
  target_compile_options(sph_warnings INTERFACE -Wno-psabi)
endif()

add_subdirectory(engine)
if(SPH_WITH_SERVICE AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/service/CMakeLists.txt)
  add_subdirectory(service)
endif()

enable_testing()
add_subdirectory(tests)
