find_package(benchmark REQUIRED)
find_package(orocos_kdl REQUIRED)

# Benchmarks run duet and KDL side by side in one binary on the same inputs.
add_library(duet_bench_support INTERFACE)
target_link_libraries(duet_bench_support INTERFACE duet::duet benchmark::benchmark ${orocos_kdl_LIBRARIES})
target_include_directories(duet_bench_support INTERFACE ${orocos_kdl_INCLUDE_DIRS} ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(duet_bench_support INTERFACE DUET_ROBOTS_DIR="${DUET_ROBOTS_DIR}")

add_executable(bench_kinematics bench_kinematics.cpp)
target_link_libraries(bench_kinematics PRIVATE duet_bench_support)

add_executable(bench_ik bench_ik.cpp)
target_link_libraries(bench_ik PRIVATE duet_bench_support)

add_executable(bench_time bench_time.cpp)
target_link_libraries(bench_time PRIVATE duet_bench_support)

add_executable(bench_collision bench_collision.cpp)
target_link_libraries(bench_collision PRIVATE duet_bench_support)

add_executable(bench_controller bench_controller.cpp)
target_link_libraries(bench_controller PRIVATE duet_bench_support)

# The round trip through the reference system's middleware (ZeroC Ice), when
# duet-teleop is built with it: a plain program (real-time, not Google
# Benchmark's loop), starting its own icebox.
if(TARGET duet_ice)
  add_executable(bench_ice_roundtrip bench_ice_roundtrip.cpp)
  target_link_libraries(bench_ice_roundtrip PRIVATE duet_ice)
  target_compile_definitions(bench_ice_roundtrip PRIVATE
    DUET_BENCH_LAB_CONFIG="${PROJECT_SOURCE_DIR}/examples/config/dual_arm_gen3.json")
endif()

# The clouds' wire codec (examples/perception/cloud_codec.hpp, libzstd) against
# the reference system's plain 72-bit points and, when installed, Google's
# Draco (Debian's libdraco-dev): a plain program printing one table.
find_package(zstd REQUIRED)
add_executable(bench_cloud_codec bench_cloud_codec.cpp)
target_link_libraries(bench_cloud_codec PRIVATE duet::duet zstd::libzstd_shared)
target_include_directories(bench_cloud_codec PRIVATE "${PROJECT_SOURCE_DIR}/examples")
find_package(draco QUIET)
if(TARGET draco::draco)
  target_link_libraries(bench_cloud_codec PRIVATE draco::draco)
  target_compile_definitions(bench_cloud_codec PRIVATE DUET_BENCH_WITH_DRACO)
endif()
