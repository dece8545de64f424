# assys: C++17 performance core (camera geometry, CSS corners, trinocular matching) and its
# pybind11 module assys._core. Built by scikit-build-core (pyproject.toml) or plain CMake.
cmake_minimum_required(VERSION 3.18)
project(assys VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(ASSYS_BUILD_PYTHON "Build the pybind11 module assys._core" ON)
option(ASSYS_BUILD_TESTS "Build the C++ gtest suite (run by ctest)" OFF)
option(ASSYS_BUILD_BENCH "Build the Google Benchmark micro-benchmarks" OFF)

# Debian splits OpenCV per module; OpenCVConfig.cmake only comes with the full libopencv-dev.
# Use it when present, otherwise find the three per-module -dev packages directly.
find_package(OpenCV QUIET COMPONENTS core imgproc calib3d)
if(NOT OpenCV_FOUND)
  find_path(OpenCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
  set(OpenCV_LIBS "")
  foreach(component core imgproc calib3d)
    find_library(OpenCV_${component}_LIBRARY NAMES opencv_${component} REQUIRED)
    add_library(opencv_${component} UNKNOWN IMPORTED)
    set_target_properties(opencv_${component} PROPERTIES IMPORTED_LOCATION ${OpenCV_${component}_LIBRARY}
                          INTERFACE_INCLUDE_DIRECTORIES ${OpenCV_INCLUDE_DIR})
    list(APPEND OpenCV_LIBS opencv_${component})
  endforeach()
  message(STATUS "OpenCV (per-module Debian packages): ${OpenCV_INCLUDE_DIR}")
endif()
find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# Warning flags live here and nowhere else.
add_library(assys_warnings INTERFACE)
target_compile_options(assys_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wno-unused-parameter)

# The core library: one .cpp per header under cpp/include/assys/.
file(GLOB ASSYS_CORE_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cpp/src/*.cpp)
add_library(assys_core STATIC ${ASSYS_CORE_SOURCES})
target_include_directories(assys_core PUBLIC ${PROJECT_SOURCE_DIR}/cpp/include)
target_link_libraries(assys_core PUBLIC ${OpenCV_LIBS} Eigen3::Eigen PRIVATE assys_warnings)
set_target_properties(assys_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_compile_options(assys_core PRIVATE -O3)
set_source_files_properties(${PROJECT_SOURCE_DIR}/cpp/src/change_detection.cpp PROPERTIES COMPILE_OPTIONS -fno-trapping-math)  # float compares vectorise
# the clearance certificate reproduces the Python arithmetic bit for bit: no FMA contraction
set_source_files_properties(${PROJECT_SOURCE_DIR}/cpp/src/clearance.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
set_source_files_properties(${PROJECT_SOURCE_DIR}/cpp/src/route.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)

if(ASSYS_BUILD_PYTHON)
  find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)
  # Bindings: one file per area, each exposing register_<area>(py::module_&); module.cpp calls them.
  file(GLOB ASSYS_BINDING_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cpp/bindings/*.cpp)
  pybind11_add_module(_core ${ASSYS_BINDING_SOURCES})
  target_link_libraries(_core PRIVATE assys_core assys_warnings)
  target_compile_definitions(_core PRIVATE ASSYS_VERSION="${PROJECT_VERSION}")
  install(TARGETS _core DESTINATION assys)
endif()

if(ASSYS_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  file(GLOB ASSYS_TEST_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cpp/tests/*_test.cpp)
  add_executable(assys_cpp_tests ${ASSYS_TEST_SOURCES})
  target_link_libraries(assys_cpp_tests PRIVATE assys_core assys_warnings GTest::gtest GTest::gtest_main)
  target_include_directories(assys_cpp_tests PRIVATE ${PROJECT_SOURCE_DIR}/cpp)
  gtest_discover_tests(assys_cpp_tests DISCOVERY_TIMEOUT 60)
endif()

if(ASSYS_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  file(GLOB ASSYS_BENCH_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/bench/cpp/*_bench.cpp)
  foreach(src ${ASSYS_BENCH_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE assys_core benchmark::benchmark benchmark::benchmark_main)
    target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/cpp)
    target_compile_options(${name} PRIVATE -O3)
  endforeach()
endif()
