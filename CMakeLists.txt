cmake_minimum_required(VERSION 3.25)
project(duet VERSION 0.1.0
        DESCRIPTION "Kinematics and safety layer for dual-arm VR teleoperation"
        LANGUAGES CXX)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

option(DUET_BUILD_TESTS "Build duet's tests" ${PROJECT_IS_TOP_LEVEL})
option(DUET_BUILD_EXAMPLES "Build duet's examples" ${PROJECT_IS_TOP_LEVEL})
option(DUET_BUILD_BENCHMARKS "Build duet's benchmarks (needs KDL and Google Benchmark)" ${PROJECT_IS_TOP_LEVEL})
option(DUET_BUILD_FUZZERS "Build duet's libFuzzer targets (needs clang)" OFF)
option(DUET_INSTALL "Generate duet's install rules" ${PROJECT_IS_TOP_LEVEL})
option(DUET_WITH_KORTEX "Build the Kinova Gen3 driver over Kinova's Kortex C++ API (not in Debian; examples/kinova/README.md)" OFF)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(urdfdom REQUIRED)

add_library(duet INTERFACE)
add_library(duet::duet ALIAS duet)
target_include_directories(duet INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(duet INTERFACE cxx_std_23)
# No FCL: its GJK over-estimates capsule–box distances (the unsafe
# direction), so duet computes its primitives' distances in closed form.
target_link_libraries(duet INTERFACE Eigen3::Eigen urdfdom::urdfdom_model)

# Robot descriptions shipped with the library (Gen3, the dual-arm robot).
set(DUET_ROBOTS_DIR "${CMAKE_CURRENT_SOURCE_DIR}/examples/robots")

if(DUET_INSTALL)
  set(DUET_CMAKE_DIR "${CMAKE_INSTALL_DATADIR}/cmake/duet")
  install(DIRECTORY include/ DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}")
  install(DIRECTORY examples/robots/ DESTINATION "${CMAKE_INSTALL_DATADIR}/duet/robots")
  install(TARGETS duet EXPORT duetTargets)
  install(EXPORT duetTargets NAMESPACE duet:: DESTINATION "${DUET_CMAKE_DIR}")
  configure_package_config_file(cmake/duetConfig.cmake.in
    "${CMAKE_CURRENT_BINARY_DIR}/duetConfig.cmake"
    INSTALL_DESTINATION "${DUET_CMAKE_DIR}"
    PATH_VARS CMAKE_INSTALL_DATADIR)
  write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/duetConfigVersion.cmake"
    COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
  install(FILES "${CMAKE_CURRENT_BINARY_DIR}/duetConfig.cmake"
                "${CMAKE_CURRENT_BINARY_DIR}/duetConfigVersion.cmake"
          DESTINATION "${DUET_CMAKE_DIR}")
endif()

if(DUET_BUILD_EXAMPLES OR DUET_BUILD_TESTS)
  include(cmake/duet_bullet.cmake)  # the simulator of the examples and their tests
endif()
if(DUET_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(DUET_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(DUET_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
if(DUET_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
