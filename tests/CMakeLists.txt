find_package(Catch2 2 REQUIRED)
find_package(orocos_kdl REQUIRED)
include(Catch)

# Kinova's own Gen3 URDF (BSD-3, with its licence), the oracle for gen3.urdf.
# Kept in the repository so that a fresh clone runs the reference test; a
# normal variable, so that a stale cache entry cannot point elsewhere.
set(DUET_KINOVA_REFERENCE_URDF "${CMAKE_CURRENT_SOURCE_DIR}/reference/kinova_gen3_7dof.urdf")
if(NOT EXISTS "${DUET_KINOVA_REFERENCE_URDF}")
  message(FATAL_ERROR "Kinova's reference URDF is missing: ${DUET_KINOVA_REFERENCE_URDF}")
endif()

# Catch2's main, compiled once; the KDL oracle for every test that needs it.
add_library(duet_test_support STATIC test_main.cpp)
target_link_libraries(duet_test_support PUBLIC duet::duet Catch2::Catch2 ${orocos_kdl_LIBRARIES})
target_include_directories(duet_test_support PUBLIC ${orocos_kdl_INCLUDE_DIRS})
target_compile_definitions(duet_test_support PUBLIC
  DUET_ROBOTS_DIR="${DUET_ROBOTS_DIR}"
  DUET_KINOVA_REFERENCE_URDF="${DUET_KINOVA_REFERENCE_URDF}")

# duet_add_test(name [TIMEOUT seconds] sources...)
# Each test case is one CTest entry, run by its name. A name with ';' is cut
# into several by CMake's lists, each matching no test case: with
# `--warn NoTests` such an entry fails instead of passing without running
# anything. (Test names use ',' instead; '[' and ']' merge entries.)
function(duet_add_test name)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "TIMEOUT" "")
  add_executable(${name} ${arg_UNPARSED_ARGUMENTS})
  target_link_libraries(${name} PRIVATE duet_test_support)
  if(arg_TIMEOUT)
    catch_discover_tests(${name} TEST_PREFIX "${name}: " EXTRA_ARGS --warn NoTests PROPERTIES TIMEOUT ${arg_TIMEOUT})
  else()
    catch_discover_tests(${name} TEST_PREFIX "${name}: " EXTRA_ARGS --warn NoTests)
  endif()
endfunction()

# The hostile-file tests run in well under a second; the timeout catches a
# check that turns quadratic again (32 000 joints once took minutes).
duet_add_test(test_model TIMEOUT 120 test_urdf_errors.cpp)
duet_add_test(test_kinematics test_kinematics.cpp test_sincos.cpp)
duet_add_test(test_ik test_ik.cpp test_resolved_rate.cpp test_resolved_rate_kinematics.cpp)
duet_add_test(test_time test_timestamp_buffer.cpp)
duet_add_test(test_safety test_command_validation.cpp test_dead_man.cpp test_rate_limiter.cpp test_stop_profile.cpp)
# FCL is the oracle of the separation bound and of the closed-loop tests.
find_package(fcl REQUIRED)
duet_add_test(test_collision test_self_collision.cpp test_environment.cpp test_separation_bound.cpp)
target_link_libraries(test_collision PRIVATE fcl)
duet_add_test(test_control test_teleop_mapping.cpp test_output_monitor.cpp test_braking_guard.cpp test_stop_tool_speed.cpp test_guard_subset.cpp test_tool_speed_near.cpp)
# The controller in closed loop against a kinematic plant; FCL recomputes
# every distance from the logged joint positions (an oracle apart from duet's
# own closed forms).
duet_add_test(test_controller TIMEOUT 900 test_controller.cpp test_controller_fuzz.cpp)
target_link_libraries(test_controller PRIVATE fcl)
# The lab's configuration file (JSON, nlohmann/json from Debian).
find_package(nlohmann_json 3 REQUIRED)
duet_add_test(test_config test_config_json.cpp)
target_link_libraries(test_config PRIVATE nlohmann_json::nlohmann_json)
duet_add_test(test_spsc test_spsc.cpp)
find_package(Threads REQUIRED)
target_link_libraries(test_spsc PRIVATE Threads::Threads)
duet_add_test(test_no_alloc test_no_alloc.cpp)
duet_add_test(test_reference_gen3 test_reference_gen3.cpp)
# The perception pipeline (include/duet/perception) against closed forms and
# brute force; the clouds' wire codec (examples/perception: quantised
# positions and colours through libzstd, Debian's libzstd-dev).
duet_add_test(test_perception test_perception.cpp)
find_package(zstd REQUIRED)
duet_add_test(test_cloud_codec TIMEOUT 300 test_cloud_codec.cpp test_cloud_pipeline.cpp)
target_include_directories(test_cloud_codec PRIVATE "${PROJECT_SOURCE_DIR}/examples")
target_link_libraries(test_cloud_codec PRIVATE zstd::libzstd_shared)

# duet-inspect's exit codes and JSON, for good and bad input, by running the
# binary (a CMake script: string(JSON) parses what it prints).
if(TARGET duet-inspect)
  add_test(NAME duet_inspect
           COMMAND ${CMAKE_COMMAND} -DINSPECT=$<TARGET_FILE:duet-inspect> -DROBOTS=${DUET_ROBOTS_DIR}
                   -DWORK=${CMAKE_CURRENT_BINARY_DIR}/duet_inspect
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/test_duet_inspect.cmake)
  set_tests_properties(duet_inspect PROPERTIES TIMEOUT 120)
endif()

# Benchmarks keep stdout for Google Benchmark, so --benchmark_format=json is
# valid JSON (two binaries share side_by_side.hpp's printing with the rest).
if(DUET_BUILD_BENCHMARKS)
  foreach(bench bench_kinematics bench_time)
    add_test(NAME ${bench}_json
             COMMAND ${CMAKE_COMMAND} -DBENCHMARK=$<TARGET_FILE:${bench}>
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/test_benchmark_json.cmake)
    set_tests_properties(${bench}_json PROPERTIES TIMEOUT 300)
  endforeach()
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
  # The wire codec's decoder, fed anything (tests/fuzz/fuzz_cloud_decoder.cpp).
  add_test(NAME fuzz_cloud_decoder
           COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DSECONDS=30 -DTARGET=fuzz_cloud_decoder
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/run_fuzzer.cmake
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  # One at a time: both build the fuzz preset in the same folder.
  set_tests_properties(fuzz_urdf_loader fuzz_cloud_decoder PROPERTIES TIMEOUT 900 RESOURCE_LOCK fuzz_preset)
else()
  message(WARNING "clang++-19 not found: the fuzz test is not registered (scripts/install-deps.sh installs it)")
endif()

# The teleop app's parts (examples/teleop, examples/sim): the operator
# sources, the run folder's checker, and with Bullet the simulator, the task
# scenes and whole episodes of the app.
set(DUET_EXAMPLES_DIR "${PROJECT_SOURCE_DIR}/examples")
duet_add_test(test_operator_source test_operator_source.cpp test_ice_messages.cpp)
target_include_directories(test_operator_source PRIVATE ${DUET_EXAMPLES_DIR})
target_link_libraries(test_operator_source PRIVATE nlohmann_json::nlohmann_json)
# The checker is written apart from the controller: it reads only the run
# folder (examples/teleop/RUN_FOLDER.md) and the lab's own files (the config
# JSON, the URDF through TinyXML, Debian's libtinyxml-dev, which
# liburdfdom-dev depends on), and includes nothing of duet.
find_path(TINYXML_INCLUDE_DIR tinyxml.h)
find_library(TINYXML_LIBRARY tinyxml)
if(NOT TINYXML_INCLUDE_DIR OR NOT TINYXML_LIBRARY)
  message(FATAL_ERROR "TinyXML (tinyxml.h, libtinyxml) not found: duet-check-run reads the URDF with it (apt-get install libtinyxml-dev)")
endif()
add_executable(duet-check-run teleop/check_run.cpp)
target_compile_features(duet-check-run PRIVATE cxx_std_23)
target_include_directories(duet-check-run PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(duet-check-run SYSTEM PRIVATE ${TINYXML_INCLUDE_DIR})
target_link_libraries(duet-check-run PRIVATE nlohmann_json::nlohmann_json ${TINYXML_LIBRARY})
duet_add_test(test_check_run TIMEOUT 120 teleop/test_check_run.cpp)
target_include_directories(test_check_run PRIVATE ${DUET_EXAMPLES_DIR} ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(test_check_run SYSTEM PRIVATE ${TINYXML_INCLUDE_DIR})
target_link_libraries(test_check_run PRIVATE nlohmann_json::nlohmann_json ${TINYXML_LIBRARY})
target_compile_definitions(test_check_run PRIVATE DUET_CHECK_RUN_EXE="$<TARGET_FILE:duet-check-run>"
                           DUET_SCRIPTS_DIR="${PROJECT_SOURCE_DIR}/scripts"
                           DUET_EXAMPLE_CONFIG="${DUET_EXAMPLES_DIR}/config/dual_arm_gen3.json")
add_dependencies(test_check_run duet-check-run)
if(DUET_HAVE_BULLET)
  duet_add_test(test_bullet_robot TIMEOUT 600 test_bullet_robot.cpp)
  target_include_directories(test_bullet_robot PRIVATE ${DUET_EXAMPLES_DIR})
  target_link_libraries(test_bullet_robot PRIVATE duet::bullet)
  duet_add_test(test_task_scene TIMEOUT 600 test_task_scene.cpp)
  target_include_directories(test_task_scene PRIVATE ${DUET_EXAMPLES_DIR})
  target_link_libraries(test_task_scene PRIVATE duet::bullet)
  # The drivers' own logic, apart from any middleware or SDK: the emulated
  # Gen3 (first-order actuators, latency, jitter, the late-command stop) and
  # the Kortex adapter's pure functions (units, framing, feedback, watchdog).
  duet_add_test(test_drivers TIMEOUT 600 test_emulated_gen3.cpp test_kortex_logic.cpp)
  target_include_directories(test_drivers PRIVATE ${DUET_EXAMPLES_DIR})
  target_link_libraries(test_drivers PRIVATE duet::bullet)
  # The simulated sensors (examples/sim/sim_sensors.hpp): the LiDAR, the 360°
  # image and the stereo depth grid cast in a Bullet scene, against closed forms.
  duet_add_test(test_sim_sensors TIMEOUT 600 test_sim_sensors.cpp test_cloud_twin.cpp)
  target_include_directories(test_sim_sensors PRIVATE ${DUET_EXAMPLES_DIR})
  target_link_libraries(test_sim_sensors PRIVATE duet::bullet)
endif()
# Whole episodes of the app, judged by the checker (test_teleop_run.cmake).
if(TARGET duet-teleop)
  foreach(mode tasks adversarial faults kinematic cloud)
    add_test(NAME teleop_${mode}
             COMMAND ${CMAKE_COMMAND} -DAPP=$<TARGET_FILE:duet-teleop> -DCHECK=$<TARGET_FILE:duet-check-run>
                     -DWORK=${CMAKE_CURRENT_BINARY_DIR}/teleop_${mode} -DMODE=${mode}
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/test_teleop_run.cmake)
    set_tests_properties(teleop_${mode} PROPERTIES TIMEOUT 1200)
  endforeach()
endif()

# The reference system's middleware over loopback (tests/ice): IceStorm in an
# IceBox of the test's own, the fake front-end, duet-teleop subscribed and
# driving the simulator through served KinovaArm components.
if(TARGET duet-teleop AND TARGET duet_ice)
  find_program(DUET_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)  # Debian's, with python3-zeroc-ice
  find_program(DUET_ICEBOX icebox)
  if(DUET_PYTHON3 AND DUET_ICEBOX)
    foreach(mode follow malformed served)
      add_test(NAME ice_${mode}
               COMMAND ${DUET_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/ice/test_ice_loopback.py ${mode}
                       --app $<TARGET_FILE:duet-teleop> --check $<TARGET_FILE:duet-check-run>
                       --frontend ${DUET_EXAMPLES_DIR}/ice/fake_frontend.py --slice ${DUET_EXAMPLES_DIR}/ice/slice
                       --work ${CMAKE_CURRENT_BINARY_DIR}/ice_${mode})
      # One at a time: each runs real-time processes that a loaded machine delays.
      set_tests_properties(ice_${mode} PROPERTIES TIMEOUT 300 RESOURCE_LOCK ice_loopback)
    endforeach()
  else()
    message(WARNING "/usr/bin/python3 or icebox not found: the Ice loopback tests are not registered "
                    "(scripts/install-deps.sh installs python3-zeroc-ice and zeroc-icebox)")
  endif()
endif()
