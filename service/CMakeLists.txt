# sph-service: the HTTP front door. Queue, launcher (mpirun sph-engine), SQLite store, telemetry
# ingest, JSON API. It links sph::case for case validation and never the solver or MPI; HDF5
# only to read a downsampled view of a snapshot for the page (snapshot_view.cpp: serial file
# access, no MPI call; the project's HDF5 build is the OpenMPI one the engine uses).
find_package(Threads REQUIRED)
find_package(ZLIB REQUIRED)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)  # EVP_Digest for sha256.cpp (libssl-dev)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

add_library(sph_service STATIC
  accuracy.cpp
  api.cpp
  archive.cpp
  client.cpp
  case_service.cpp
  config.cpp
  http_server.cpp
  ingest.cpp
  launcher.cpp
  queue.cpp
  service.cpp
  slurm_launcher.cpp
  sha256.cpp
  snapshot_view.cpp
  sqlite.cpp
  store.cpp
  store_cases.cpp
  store_ingest.cpp
  store_queries.cpp
  util.cpp)
add_library(sph::service ALIAS sph_service)
target_include_directories(sph_service PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sph_service
  PUBLIC sph_case nlohmann_json::nlohmann_json SQLite::SQLite3 PkgConfig::HTTPLIB Threads::Threads
  PRIVATE PkgConfig::HDF5P ZLIB::ZLIB OpenSSL::Crypto CLI11::CLI11 sph_warnings)
target_compile_features(sph_service PUBLIC cxx_std_20)
target_compile_options(sph_service PRIVATE -Wconversion)
target_compile_definitions(sph_service PRIVATE SPH_SERVICE_VERSION="${PROJECT_VERSION}"
  SPH_SERVICE_WEB_DIR="${CMAKE_CURRENT_SOURCE_DIR}/web/dist"
  SPH_SERVICE_REFERENCE_DIR="${PROJECT_SOURCE_DIR}/../shared/reference")

add_executable(sph-service main.cpp)
target_link_libraries(sph-service PRIVATE sph_service sph_warnings)
target_compile_options(sph-service PRIVATE -Wconversion)
