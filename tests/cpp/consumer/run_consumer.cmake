# ctest driver of the find_package consumer test:
#   1. install the build tree of sparsemocap into a fresh temporary prefix,
#   2. configure and build tests/cpp/consumer against that prefix only,
#   3. run the consumer,
#   4. when EXAMPLES_DIR is given: configure and build the example programs
#      (examples/cpp) against the same prefix and run reconstruct_stream: its
#      usage and error exits, and, with EXAMPLE_DATA_TOOL (make_example_data),
#      a replay of a database clip that must follow that clip.
# Variables (-D): BUILD_DIR, SOURCE_DIR (this folder), WORK_DIR, GENERATOR,
# CONFIG, CXX_COMPILER, CXX_FLAGS, LINKER_FLAGS; optional EXAMPLES_DIR,
# EXAMPLE_DATA_TOOL.
foreach(var BUILD_DIR SOURCE_DIR WORK_DIR GENERATOR)
  if(NOT DEFINED ${var})
    message(FATAL_ERROR "run_consumer.cmake: ${var} is not set")
  endif()
endforeach()
if(NOT CONFIG)
  set(CONFIG Release)
endif()

file(REMOVE_RECURSE "${WORK_DIR}")
set(prefix "${WORK_DIR}/prefix")

function(run_step what)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "consumer test: ${what} failed (${rc})\n${out}\n${err}")
  endif()
  message(STATUS "consumer test: ${what}: ok")
  set(last_output "${out}" PARENT_SCOPE)
endfunction()

run_step("install into ${prefix}"
  "${CMAKE_COMMAND}" --install "${BUILD_DIR}" --prefix "${prefix}" --config "${CONFIG}")

# Only the public headers may be installed (never nanoflann or private ones).
file(GLOB_RECURSE installed_headers RELATIVE "${prefix}" "${prefix}/include/*")
foreach(h IN LISTS installed_headers)
  if(h MATCHES "nanoflann|json\\.hpp|_compat")
    message(FATAL_ERROR "consumer test: private header installed: ${h}")
  endif()
endforeach()

set(common_args
  -G "${GENERATOR}"
  "-DCMAKE_PREFIX_PATH=${prefix}" "-DCMAKE_BUILD_TYPE=${CONFIG}"
  # Find sparsemocap in the prefix only, not in a system location.
  -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF -DCMAKE_FIND_USE_SYSTEM_PACKAGE_REGISTRY=OFF)
if(CXX_COMPILER)
  list(APPEND common_args "-DCMAKE_CXX_COMPILER=${CXX_COMPILER}")
endif()
if(CXX_FLAGS)
  list(APPEND common_args "-DCMAKE_CXX_FLAGS=${CXX_FLAGS}")
endif()
if(LINKER_FLAGS)
  list(APPEND common_args "-DCMAKE_EXE_LINKER_FLAGS=${LINKER_FLAGS}")
endif()
set(configure_args -S "${SOURCE_DIR}" -B "${WORK_DIR}/build" ${common_args})
run_step("configure the consumer" "${CMAKE_COMMAND}" ${configure_args})
if(NOT last_output MATCHES "from ${prefix}")
  message(FATAL_ERROR "consumer test: sparsemocap was not found in ${prefix}:\n${last_output}")
endif()
run_step("build the consumer" "${CMAKE_COMMAND}" --build "${WORK_DIR}/build" --config "${CONFIG}")

find_program(consumer_exe consumer PATHS "${WORK_DIR}/build" "${WORK_DIR}/build/${CONFIG}" NO_DEFAULT_PATH)
if(NOT consumer_exe)
  message(FATAL_ERROR "consumer test: the consumer executable was not built")
endif()
run_step("run the consumer" "${consumer_exe}")
message(STATUS "${last_output}")

if(NOT EXAMPLES_DIR)
  return()
endif()

# ---------------------------------------------------------------- examples/cpp
# run_expect(<what> <exit code> <stdout|stderr> <regex> COMMAND...): run a
# command, require its exit code and a match of the regex in the stream;
# sets last_output (stdout) and last_error (stderr).
function(run_expect what expected_rc stream pattern)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(stream STREQUAL "stdout")
    set(text "${out}")
  else()
    set(text "${err}")
  endif()
  if(NOT rc STREQUAL "${expected_rc}")
    message(FATAL_ERROR "consumer test: ${what}: exit code ${rc}, expected ${expected_rc}\n"
                        "stdout:\n${out}\nstderr:\n${err}")
  endif()
  if(NOT text MATCHES "${pattern}")
    message(FATAL_ERROR "consumer test: ${what}: ${stream} does not match '${pattern}'\n"
                        "stdout:\n${out}\nstderr:\n${err}")
  endif()
  message(STATUS "consumer test: ${what}: ok")
  set(last_output "${out}" PARENT_SCOPE)
  set(last_error "${err}" PARENT_SCOPE)
endfunction()

set(ex_build "${WORK_DIR}/examples-build")
run_step("configure the examples" "${CMAKE_COMMAND}" -S "${EXAMPLES_DIR}" -B "${ex_build}" ${common_args})
string(FIND "${last_output}" "from ${prefix}" found_at)
if(found_at EQUAL -1)
  message(FATAL_ERROR "consumer test: the examples did not find sparsemocap in ${prefix}:\n${last_output}")
endif()
run_step("build the examples" "${CMAKE_COMMAND}" --build "${ex_build}" --config "${CONFIG}")
find_program(example_exe reconstruct_stream PATHS "${ex_build}" "${ex_build}/${CONFIG}" NO_DEFAULT_PATH)
if(NOT example_exe)
  message(FATAL_ERROR "consumer test: reconstruct_stream was not built")
endif()

run_expect("reconstruct_stream without arguments" 2 stderr "^usage: reconstruct_stream DB_DIR RECORDING.csv"
  "${example_exe}")
run_expect("reconstruct_stream --help" 0 stdout "^usage: reconstruct_stream DB_DIR RECORDING.csv"
  "${example_exe}" --help)
run_expect("reconstruct_stream with an unknown option" 2 stderr "unknown option '--frob'"
  "${example_exe}" db rec.csv out.bvh --frob)
run_expect("reconstruct_stream with a bad --k" 2 stderr "--k needs an integer >= 1, got 'x'"
  "${example_exe}" db rec.csv out.bvh --k x)
run_expect("reconstruct_stream on a missing database" 1 stderr
  "^reconstruct_stream: error: [^\n]*no-such-database"
  "${example_exe}" "${WORK_DIR}/no-such-database" rec.csv "${WORK_DIR}/out.bvh")

if(NOT EXAMPLE_DATA_TOOL)
  return()
endif()
set(data "${WORK_DIR}/example-data")
run_step("write the example data" "${EXAMPLE_DATA_TOOL}" "${data}")
if(NOT last_output MATCHES "replayed clip: ([^ ]+) start=([0-9]+) length=([0-9]+)")
  message(FATAL_ERROR "consumer test: unexpected output of make_example_data: ${last_output}")
endif()
set(clip "${CMAKE_MATCH_1}")
set(start "${CMAKE_MATCH_2}")
set(length "${CMAKE_MATCH_3}")
set(window 8)

run_expect("reconstruct_stream replays a clip" 0 stdout "# graph stats: frames=${length} "
  "${example_exe}" "${data}/db" "${data}/recording.csv" "${WORK_DIR}/replay.bvh" --k 8 --window ${window}
  --max-step 2 --blend 1)
set(out "${last_output}")
foreach(expected
    "# sensors: lwrist,rankle; k=8 window=8 min_path=8 max_step=2 n_paths=64 blend=1 mode=select smoothing=causal accel_edges=on"
    "missing samples: 1;"
    "# time per frame \\(Reconstructor::push\\): median [0-9.]+ ms"
    "# wrote [^\n]*replay.bvh \\(${length} frames")
  if(NOT out MATCHES "${expected}")
    message(FATAL_ERROR "consumer test: reconstruct_stream output lacks '${expected}':\n${out}")
  endif()
endforeach()
# Every frame from the window on: the best path's newest node is the
# replayed clip's own frame.
string(REGEX MATCHALL "(^|\n)[0-9][^\n]*" rows "${out}")
list(LENGTH rows n_rows)
if(NOT n_rows EQUAL length)
  message(FATAL_ERROR "consumer test: ${n_rows} frame lines for ${length} samples:\n${out}")
endif()
foreach(row IN LISTS rows)
  string(STRIP "${row}" row)
  string(REPLACE " " ";" fields "${row}")
  list(LENGTH fields n_fields)
  if(NOT n_fields EQUAL 8)
    message(FATAL_ERROR "consumer test: a frame line has ${n_fields} fields, expected 8: '${row}'")
  endif()
  list(GET fields 0 frame)
  list(GET fields 5 db_frame)
  list(GET fields 6 clip_frame)
  list(GET fields 7 clip_name)
  if(frame GREATER_EQUAL window)
    math(EXPR expected_row "${start} + ${frame}")
    if(NOT db_frame EQUAL expected_row OR NOT clip_frame EQUAL frame OR NOT clip_name STREQUAL clip)
      message(FATAL_ERROR "consumer test: frame ${frame} went to database frame ${db_frame} "
                          "(${clip_name} ${clip_frame}), expected ${expected_row} (${clip} ${frame}):\n${out}")
    endif()
  endif()
endforeach()
message(STATUS "consumer test: reconstruct_stream followed clip ${clip} (rows ${start}+)")

run_expect("reconstruct_stream without acceleration reconstruction" 0 stdout "reconstructed_frames=0 "
  "${example_exe}" "${data}/db" "${data}/recording.csv" "${WORK_DIR}/off.bvh" --k 8 --no-accel-reconstruction)
if(NOT EXISTS "${WORK_DIR}/replay.bvh" OR NOT EXISTS "${WORK_DIR}/off.bvh")
  message(FATAL_ERROR "consumer test: reconstruct_stream wrote no BVH")
endif()
file(STRINGS "${WORK_DIR}/replay.bvh" bvh_head LIMIT_COUNT 3)
if(NOT bvh_head MATCHES "^HIERARCHY;ROOT [^;]+;\\{")
  message(FATAL_ERROR "consumer test: replay.bvh does not start with a BVH hierarchy: ${bvh_head}")
endif()
run_expect("reconstruct_stream on a malformed recording" 1 stderr
  "bad\\.csv:7: column 3: not a number: '9\\.8l'"
  "${example_exe}" "${data}/db" "${data}/bad.csv" "${WORK_DIR}/bad.bvh" --k 8)
run_expect("reconstruct_stream with a sensor the recording lacks" 1 stderr "lacks sensor\\(s\\) head"
  "${example_exe}" "${data}/db" "${data}/recording.csv" "${WORK_DIR}/o.bvh" --sensors lwrist,head --k 8)
run_expect("reconstruct_stream with k above the database size" 1 stderr "exceeds the database's"
  "${example_exe}" "${data}/db" "${data}/recording.csv" "${WORK_DIR}/o.bvh" --k 100000)
