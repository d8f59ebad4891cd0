# Builds the fuzz preset and runs one fuzzer for SECONDS seconds. Fails on any
# crash.
#   cmake -DSOURCE_DIR=… -DSECONDS=60 [-DTARGET=fuzz_urdf_loader] -P run_fuzzer.cmake
# TARGET: fuzz_urdf_loader (the default; seeded with duet's own robot
# descriptions and its dictionary) or fuzz_cloud_decoder (seeded with the
# small encoded clouds in tests/fuzz/cloud_seeds, no dictionary).
if(NOT DEFINED TARGET)
  set(TARGET fuzz_urdf_loader)
endif()
if("${TARGET}" STREQUAL "fuzz_urdf_loader")
  set(seed_globs "${SOURCE_DIR}/examples/robots/*.urdf" "${SOURCE_DIR}/tests/fuzz/regressions/*")
  set(dict_option "-dict=${SOURCE_DIR}/tests/fuzz/urdf.dict")
elseif("${TARGET}" STREQUAL "fuzz_cloud_decoder")
  set(seed_globs "${SOURCE_DIR}/tests/fuzz/cloud_seeds/*")
  set(dict_option "")
else()
  message(FATAL_ERROR "unknown fuzz TARGET '${TARGET}' (fuzz_urdf_loader or fuzz_cloud_decoder)")
endif()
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

set(corpus "${build}/corpus-${TARGET}")
file(REMOVE_RECURSE ${corpus})
file(MAKE_DIRECTORY ${corpus})
# Seeds: the target's own (for the URDF loader: duet's robots, and every
# input that once failed, run first so that a regression fails at once).
file(GLOB seeds ${seed_globs})
file(COPY ${seeds} DESTINATION ${corpus})

execute_process(
  COMMAND ${build}/tests/fuzz/${TARGET} -max_total_time=${SECONDS} -seed=20261212
          -rss_limit_mb=2048 -timeout=10 ${dict_option}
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
  message(FATAL_ERROR "${TARGET} found a failing input (exit ${rc}); see the crash-/oom-/timeout- file in ${build};
  add it to the target's seeds (tests/fuzz/regressions, tests/fuzz/cloud_seeds) once fixed")
endif()
