cmake_minimum_required(VERSION 3.18)
project(grainca VERSION 0.3.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(GRAINCA_OPENMP "Parallelise the rules with OpenMP (falls back to serial, same bits)" ON)
option(GRAINCA_NATIVE "Tune for this machine's CPU (-march=native); not portable" OFF)
option(GRAINCA_APP "Build the grainca executable (needs HDF5)" ON)
# mpirun -n P grainca run ...: one lattice split over P ranks (docs/hpc.md). Never in
# the Python wheel: a wheel cannot know the cluster's MPI.
option(GRAINCA_MPI "Build the grainca executable with MPI (OpenMPI from Debian)" OFF)
if(DEFINED SKBUILD AND GRAINCA_MPI)
  message(FATAL_ERROR "GRAINCA_MPI is for the standalone executable, not the Python wheel")
endif()
if(DEFINED SKBUILD)
  option(GRAINCA_PYTHON "Build the Python module grainca._core" ON)
  option(GRAINCA_TESTS "Build the C++ unit tests" OFF)
else()
  option(GRAINCA_PYTHON "Build the Python module grainca._core" OFF)
  option(GRAINCA_TESTS "Build the C++ unit tests" ON)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(toml11 REQUIRED)
find_path(RANDOM123_INCLUDE_DIR Random123/philox.h)
if(NOT RANDOM123_INCLUDE_DIR)
  message(FATAL_ERROR "Random123 headers not found (Debian: apt-get install librandom123-dev)")
endif()

# The header-only engine.
add_library(grainca INTERFACE)
add_library(grainca::grainca ALIAS grainca)
target_include_directories(grainca INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/include> $<INSTALL_INTERFACE:include>)
target_include_directories(grainca SYSTEM INTERFACE ${RANDOM123_INCLUDE_DIR})
target_link_libraries(grainca INTERFACE Eigen3::Eigen toml11::toml11)
target_compile_definitions(grainca INTERFACE EIGEN_DONT_PARALLELIZE)
# No fused multiply-add contraction: a native build then gives the same bits as a
# portable one, and the NumPy reference in the tests can match the engine exactly.
# -fno-trapping-math lets the compiler turn the rules' selects into vector blends; it
# changes no result (grainca reads no floating-point exception flags).
target_compile_options(grainca INTERFACE $<$<CXX_COMPILER_ID:GNU,Clang>:-ffp-contract=off -fno-trapping-math>)
if(GRAINCA_OPENMP)
  find_package(OpenMP)
  if(OpenMP_CXX_FOUND)
    target_link_libraries(grainca INTERFACE OpenMP::OpenMP_CXX)
  else()
    message(WARNING "OpenMP not found: grainca runs serially (same results)")
  endif()
endif()
if(GRAINCA_NATIVE)
  target_compile_options(grainca INTERFACE -march=native)
  target_compile_definitions(grainca INTERFACE GRAINCA_NATIVE_BUILD)
endif()

set(GRAINCA_WARNINGS $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra -Wno-unknown-pragmas>)

# The git commit of this build (cmake/build_commit.cmake: "unknown" outside a git
# checkout, "-dirty" with uncommitted engine changes), for grainca --version and
# grainca._core.build_commit, which every generated artefact records
# (python/grainca/provenance.py). Read at every build, not only at configure time, so a
# commit made since is never missed; the header changes, and its one includer
# recompiles (cpp/build_commit.cpp, one line), only when the commit does.
set(GRAINCA_GENERATED_DIR ${CMAKE_CURRENT_BINARY_DIR}/generated)
add_custom_target(grainca_build_commit
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}
          -DOUTPUT=${GRAINCA_GENERATED_DIR}/grainca_build_commit.hpp -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/build_commit.cmake
  BYPRODUCTS ${GRAINCA_GENERATED_DIR}/grainca_build_commit.hpp
  VERBATIM)

# HDF5 I/O (cpp/include/grainca/io/): only the executable and its tests use it;
# the engine headers and the Python module do not include HDF5.
if(GRAINCA_APP OR GRAINCA_TESTS)
  # FindHDF5 checks its libraries by compiling a C program; CMake before 3.26 refuses
  # that unless C is enabled (Debian 12 has 3.25). Only HDF5 needs C.
  enable_language(C)
  find_package(HDF5 REQUIRED COMPONENTS C HL)
  add_library(grainca_io INTERFACE)
  target_link_libraries(grainca_io INTERFACE grainca ${HDF5_HL_LIBRARIES} ${HDF5_C_LIBRARIES} ${HDF5_LIBRARIES})
  target_include_directories(grainca_io SYSTEM INTERFACE ${HDF5_INCLUDE_DIRS})
  target_compile_definitions(grainca_io INTERFACE ${HDF5_DEFINITIONS})
endif()

if(GRAINCA_APP)
  # The command line's parser (header-only; Debian: libcli11-dev).
  find_package(CLI11 2.1 CONFIG REQUIRED)
  add_executable(grainca_app cpp/app/main.cpp cpp/build_commit.cpp)
  set_target_properties(grainca_app PROPERTIES OUTPUT_NAME grainca)
  target_link_libraries(grainca_app PRIVATE grainca_io CLI11::CLI11)
  target_compile_options(grainca_app PRIVATE ${GRAINCA_WARNINGS})
  target_include_directories(grainca_app PRIVATE ${GRAINCA_GENERATED_DIR})
  add_dependencies(grainca_app grainca_build_commit)
  if(GRAINCA_MPI)
    find_package(MPI REQUIRED COMPONENTS CXX)
    target_link_libraries(grainca_app PRIVATE MPI::MPI_CXX)
    target_compile_definitions(grainca_app PRIVATE GRAINCA_MPI)
  endif()
  if(DEFINED SKBUILD)
    # The executable goes inside the package (grainca/bin/grainca), where a repaired
    # wheel's RPATH reaches the libraries auditwheel bundles beside the package
    # (tools/wheel.sh); a copy in the scripts directory would lose them once pip moves
    # it to the environment's bin/. What pip puts on PATH there is a launcher of it.
    install(TARGETS grainca_app RUNTIME DESTINATION grainca/bin)
    install(PROGRAMS python/scripts/grainca DESTINATION ${SKBUILD_SCRIPTS_DIR})
  else()
    install(TARGETS grainca_app RUNTIME DESTINATION bin)
  endif()
endif()

if(GRAINCA_PYTHON)
  find_package(Python REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core cpp/python/module.cpp cpp/build_commit.cpp)
  target_link_libraries(_core PRIVATE grainca)
  target_compile_options(_core PRIVATE ${GRAINCA_WARNINGS})
  target_include_directories(_core PRIVATE ${GRAINCA_GENERATED_DIR})
  add_dependencies(_core grainca_build_commit)
  install(TARGETS _core DESTINATION grainca)
endif()

if(GRAINCA_TESTS)
  enable_testing()
  find_package(Catch2 REQUIRED)
  include(Catch)
  file(GLOB GRAINCA_TEST_SOURCES CONFIGURE_DEPENDS cpp/tests/*.cpp)
  if(GRAINCA_TEST_SOURCES)
    add_executable(grainca_tests ${GRAINCA_TEST_SOURCES})
    target_link_libraries(grainca_tests PRIVATE grainca Catch2::Catch2)
    target_compile_options(grainca_tests PRIVATE ${GRAINCA_WARNINGS})
    catch_discover_tests(grainca_tests)
  endif()
  # The HDF5 output, checkpoints and exact continuation (their own binary: they link HDF5).
  file(GLOB GRAINCA_IO_TEST_SOURCES CONFIGURE_DEPENDS cpp/tests/io/*.cpp)
  add_executable(grainca_io_tests ${GRAINCA_IO_TEST_SOURCES})
  target_link_libraries(grainca_io_tests PRIVATE grainca_io Catch2::Catch2)
  target_compile_options(grainca_io_tests PRIVATE ${GRAINCA_WARNINGS})
  catch_discover_tests(grainca_io_tests)
  # The rule contract (rule.hpp) is checked at compile time: a rule that lacks one
  # declaration must fail to compile with the static_assert that names it. Each case is
  # a target outside the default build, which its test builds (serially: one build
  # directory) and whose output must hold the message; "complete" must build.
  set(GRAINCA_CONTRACT_CASES complete on counters active)
  set(GRAINCA_CONTRACT_complete "")
  set(GRAINCA_CONTRACT_on "rule contract \\(rule.hpp\\): a rule declares static bool on\\(const Params&, const Scene&\\)")
  set(GRAINCA_CONTRACT_counters "rule contract \\(rule.hpp\\): a rule declares static std::vector<CounterSpec> counters\\(\\)")
  set(GRAINCA_CONTRACT_active "rule contract \\(rule.hpp\\): a rule with can_stop = true declares std::uint64_t active")
  foreach(piece IN LISTS GRAINCA_CONTRACT_CASES)
    add_executable(rule_contract_${piece} EXCLUDE_FROM_ALL cpp/tests/compile_fail/rule_contract.cpp)
    target_link_libraries(rule_contract_${piece} PRIVATE grainca)
    add_test(NAME rule_contract_${piece}
             COMMAND ${CMAKE_COMMAND} --build ${CMAKE_BINARY_DIR} --target rule_contract_${piece})
    set_tests_properties(rule_contract_${piece} PROPERTIES RESOURCE_LOCK grainca_build_dir)
    if(NOT piece STREQUAL "complete")
      string(TOUPPER ${piece} upper)
      target_compile_definitions(rule_contract_${piece} PRIVATE RULE_WITHOUT_${upper})
      # The message, and no error from inside the registry's lambdas.
      set_tests_properties(rule_contract_${piece} PROPERTIES
        PASS_REGULAR_EXPRESSION "${GRAINCA_CONTRACT_${piece}}" FAIL_REGULAR_EXPRESSION "lambda|add_checked")
    endif()
  endforeach()
endif()

# benchmarks/limits.cpp: memory bandwidth and Philox rate with the engine's own flags
# (docs/performance.md). benchmarks/run.py compiles it itself unless given --limits-exe.
option(GRAINCA_BENCHMARKS "Build grainca_limits, the limits program of the benchmarks" OFF)
if(GRAINCA_BENCHMARKS)
  add_executable(grainca_limits benchmarks/limits.cpp)
  target_link_libraries(grainca_limits PRIVATE grainca)
  target_compile_options(grainca_limits PRIVATE ${GRAINCA_WARNINGS})
endif()
