find_package(Catch2 2 REQUIRED)
find_package(orocos_kdl REQUIRED)
include(Catch)

set(DUET_KINOVA_REFERENCE_URDF "${PROJECT_SOURCE_DIR}/../shared/reference/kinova_gen3_7dof.urdf"
    CACHE FILEPATH "Kinova's own Gen3 URDF, the oracle for gen3.urdf")

# Catch2's main, compiled once; the KDL oracle for every test that needs it.
add_library(duet_test_support STATIC test_main.cpp)
target_link_libraries(duet_test_support PUBLIC duet::duet Catch2::Catch2 ${orocos_kdl_LIBRARIES})
target_include_directories(duet_test_support PUBLIC ${orocos_kdl_INCLUDE_DIRS})
target_compile_definitions(duet_test_support PUBLIC
  DUET_ROBOTS_DIR="${DUET_ROBOTS_DIR}"
  DUET_KINOVA_REFERENCE_URDF="${DUET_KINOVA_REFERENCE_URDF}")

function(duet_add_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE duet_test_support)
  catch_discover_tests(${name} TEST_PREFIX "${name}: ")
endfunction()

duet_add_test(test_model test_urdf_errors.cpp)
duet_add_test(test_kinematics test_kinematics.cpp test_sincos.cpp)
duet_add_test(test_ik test_ik.cpp test_resolved_rate.cpp)
duet_add_test(test_time test_timestamp_buffer.cpp)
duet_add_test(test_safety test_command_validation.cpp test_dead_man.cpp test_rate_limiter.cpp)
duet_add_test(test_collision test_self_collision.cpp)
duet_add_test(test_spsc test_spsc.cpp)
find_package(Threads REQUIRED)
target_link_libraries(test_spsc PRIVATE Threads::Threads)
duet_add_test(test_no_alloc test_no_alloc.cpp)
if(EXISTS "${DUET_KINOVA_REFERENCE_URDF}")
  duet_add_test(test_reference_gen3 test_reference_gen3.cpp)
else()
  message(WARNING "Kinova's reference URDF not found at ${DUET_KINOVA_REFERENCE_URDF}: "
                  "the gen3.urdf reference test is not built")
endif()

add_subdirectory(packaging)

# The loader's libFuzzer target, built with clang in its own preset and run
# for a bounded time.
find_program(DUET_CLANG_FOR_FUZZING clang++-19)
if(DUET_CLANG_FOR_FUZZING)
  add_test(NAME fuzz_urdf_loader
           COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DSECONDS=60
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/run_fuzzer.cmake
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(fuzz_urdf_loader PROPERTIES TIMEOUT 900)
else()
  message(WARNING "clang++-19 not found: the fuzz test is not registered (scripts/install-deps.sh installs it)")
endif()
