cmake_minimum_required(VERSION 3.18)
project(grainca VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(GRAINCA_OPENMP "Parallelise the rules with OpenMP (falls back to serial, same bits)" ON)
option(GRAINCA_NATIVE "Tune for this machine's CPU (-march=native); not portable" OFF)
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

if(GRAINCA_PYTHON)
  find_package(Python REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core cpp/python/module.cpp)
  target_link_libraries(_core PRIVATE grainca)
  target_compile_options(_core PRIVATE ${GRAINCA_WARNINGS})
  install(TARGETS _core DESTINATION grainca)
endif()

if(GRAINCA_TESTS)
  enable_testing()
  find_package(Catch2 REQUIRED)
  file(GLOB GRAINCA_TEST_SOURCES CONFIGURE_DEPENDS cpp/tests/*.cpp)
  add_executable(grainca_tests ${GRAINCA_TEST_SOURCES})
  target_link_libraries(grainca_tests PRIVATE grainca Catch2::Catch2)
  target_compile_options(grainca_tests PRIVATE ${GRAINCA_WARNINGS})
  include(Catch)
  catch_discover_tests(grainca_tests)
endif()

# benchmarks/limits.cpp: memory bandwidth and Philox rate with the engine's own flags
# (docs/performance.md). benchmarks/run.py compiles it itself unless given --limits-exe.
option(GRAINCA_BENCHMARKS "Build grainca_limits, the limits program of the benchmarks" OFF)
if(GRAINCA_BENCHMARKS)
  add_executable(grainca_limits benchmarks/limits.cpp)
  target_link_libraries(grainca_limits PRIVATE grainca)
  target_compile_options(grainca_limits PRIVATE ${GRAINCA_WARNINGS})
endif()
