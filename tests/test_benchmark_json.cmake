# A benchmark binary run with --benchmark_format=json prints one valid JSON
# document on stdout (Google Benchmark's), and its own tables on stderr.
#   cmake -DBENCHMARK=path/to/bench_x -P test_benchmark_json.cmake
cmake_minimum_required(VERSION 3.25)
if(NOT DEFINED BENCHMARK)
  message(FATAL_ERROR "test_benchmark_json.cmake needs -DBENCHMARK=…")
endif()
execute_process(COMMAND ${BENCHMARK} --benchmark_format=json --benchmark_min_time=0.01
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err TIMEOUT 300)
if(NOT rc STREQUAL "0")
  message(FATAL_ERROR "${BENCHMARK} exited with '${rc}'\n${err}")
endif()
string(JSON count ERROR_VARIABLE json_error LENGTH "${out}" benchmarks)
string(STRIP "${out}" stripped)
if(json_error OR NOT stripped MATCHES "^{.*}$")
  message(FATAL_ERROR "stdout of ${BENCHMARK} is not one JSON document (${json_error}):\n${out}")
endif()
if(count LESS 1)
  message(FATAL_ERROR "no benchmarks in the JSON of ${BENCHMARK}")
endif()
if(err STREQUAL "")
  message(FATAL_ERROR "${BENCHMARK} printed no tables on stderr")
endif()
message(STATUS "${BENCHMARK}: ${count} benchmarks in valid JSON; tables on stderr")
