# ctest driver of the find_package consumer test:
#   1. install the build tree of sparsemocap into a fresh temporary prefix,
#   2. configure and build tests/cpp/consumer against that prefix only,
#   3. run the consumer.
# Variables (-D): BUILD_DIR, SOURCE_DIR (this folder), WORK_DIR, GENERATOR,
# CONFIG, CXX_COMPILER, CXX_FLAGS, LINKER_FLAGS.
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

set(configure_args
  -S "${SOURCE_DIR}" -B "${WORK_DIR}/build" -G "${GENERATOR}"
  "-DCMAKE_PREFIX_PATH=${prefix}" "-DCMAKE_BUILD_TYPE=${CONFIG}"
  # Find sparsemocap in the prefix only, not in a system location.
  -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF -DCMAKE_FIND_USE_SYSTEM_PACKAGE_REGISTRY=OFF)
if(CXX_COMPILER)
  list(APPEND configure_args "-DCMAKE_CXX_COMPILER=${CXX_COMPILER}")
endif()
if(CXX_FLAGS)
  list(APPEND configure_args "-DCMAKE_CXX_FLAGS=${CXX_FLAGS}")
endif()
if(LINKER_FLAGS)
  list(APPEND configure_args "-DCMAKE_EXE_LINKER_FLAGS=${LINKER_FLAGS}")
endif()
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
