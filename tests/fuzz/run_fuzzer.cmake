# Builds the fuzz preset and runs the URDF loader fuzzer for SECONDS seconds,
# seeded with duet's own robot descriptions. Fails on any crash.
#   cmake -DSOURCE_DIR=… -DSECONDS=60 -P run_fuzzer.cmake
set(build "${SOURCE_DIR}/build/fuzz")
execute_process(COMMAND ${CMAKE_COMMAND} --preset fuzz WORKING_DIRECTORY ${SOURCE_DIR}
                OUTPUT_QUIET RESULT_VARIABLE rc)
if(rc)
  message(FATAL_ERROR "configuring the fuzz preset failed (${rc})")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --build --preset fuzz WORKING_DIRECTORY ${SOURCE_DIR}
                RESULT_VARIABLE rc)
if(rc)
  message(FATAL_ERROR "building the fuzz preset failed (${rc})")
endif()

set(corpus "${build}/corpus")
file(REMOVE_RECURSE ${corpus})
file(MAKE_DIRECTORY ${corpus})
# Seeds: duet's robots, and every input that once failed (run first, so a
# regression fails at once).
file(GLOB seeds "${SOURCE_DIR}/examples/robots/*.urdf" "${SOURCE_DIR}/tests/fuzz/regressions/*")
file(COPY ${seeds} DESTINATION ${corpus})

execute_process(
  COMMAND ${build}/tests/fuzz/fuzz_urdf_loader -max_total_time=${SECONDS} -seed=20261212
          -rss_limit_mb=2048 -timeout=10 -dict=${SOURCE_DIR}/tests/fuzz/urdf.dict
          -print_final_stats=1 -artifact_prefix=${build}/ ${corpus}
  WORKING_DIRECTORY ${build}
  RESULT_VARIABLE rc
  OUTPUT_VARIABLE out ERROR_VARIABLE out)
string(LENGTH "${out}" length)
if(length GREATER 6000)
  math(EXPR from "${length} - 6000")
  string(SUBSTRING "${out}" ${from} -1 out)
endif()
message("${out}")
if(rc)
  message(FATAL_ERROR "the fuzzer found a failing input (exit ${rc}); see the crash-/oom-/timeout- file in ${build};
  add it to tests/fuzz/regressions once fixed")
endif()
