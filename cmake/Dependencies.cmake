# Dependency lookup: find an installed package first, fetch it only when
# allowed (SPARSEMOCAP_ALLOW_DOWNLOADS, which CI turns off).
include(FetchContent)

# nanoflann: Debian's libnanoflann-dev 1.4.3 installs a config that reports
# 1.4.2, hence "1.4". It is a PRIVATE, header-only dependency of
# sparsemocap_core. When it is missing the user gets one message that says
# what to install (or that the download failed, and why), never a
# FetchContent trace: the archive is fetched with file(DOWNLOAD), whose
# status we check, instead of FetchContent.
set(_smc_nanoflann_help
  "nanoflann (header-only C++ k-d tree library, version 1.4 or newer) was not found.\n"
  "Install it with one of:\n"
  "    Debian/Ubuntu:  sudo apt-get install libnanoflann-dev\n"
  "    Homebrew:       brew install nanoflann\n"
  "    conda-forge:    conda install -c conda-forge nanoflann\n"
  "or, with access to github.com, let the build download it (pip's default):\n"
  "    cmake -DSPARSEMOCAP_ALLOW_DOWNLOADS=ON ...\n"
  "    SPARSEMOCAP_ALLOW_DOWNLOADS=ON pip install .\n"
  "An installation in another prefix is found with -Dnanoflann_ROOT=PREFIX.")

# Download and unpack the pinned release; on failure stop with the help text
# and the reason. Pinned by the SHA-256 of the release archive (the same pin
# Homebrew's formula uses), which fixes the content as firmly as a commit id.
# A mirror or a local copy (file:///path/v1.7.0.tar.gz) can stand in for the
# release address; the pin still applies.
set(SPARSEMOCAP_NANOFLANN_URL "https://github.com/jlblancoc/nanoflann/archive/refs/tags/v1.7.0.tar.gz"
    CACHE STRING "Where to download the nanoflann v1.7.0 release archive from")
set(SPARSEMOCAP_NANOFLANN_SHA256 "5e0b05a209aa61e0b0377bcad8b6978862b17f096f67dbab1630ec9593aa075d"
    CACHE STRING "SHA-256 of the nanoflann release archive")
mark_as_advanced(SPARSEMOCAP_NANOFLANN_URL SPARSEMOCAP_NANOFLANN_SHA256)
function(_smc_fetch_nanoflann out_include_dir)
  set(version 1.7.0)
  set(sha256 "${SPARSEMOCAP_NANOFLANN_SHA256}")
  set(url "${SPARSEMOCAP_NANOFLANN_URL}")
  set(archive "${CMAKE_BINARY_DIR}/_deps/nanoflann-${version}.tar.gz")
  set(unpacked "${CMAKE_BINARY_DIR}/_deps/nanoflann-${version}")
  if(EXISTS "${unpacked}/include/nanoflann.hpp")
    set(${out_include_dir} "${unpacked}/include" PARENT_SCOPE)
    return()
  endif()
  message(STATUS "sparsemocap: nanoflann not found, downloading v${version}")
  file(DOWNLOAD "${url}" "${archive}" STATUS status INACTIVITY_TIMEOUT 30 TIMEOUT 300)
  list(GET status 0 code)
  list(GET status 1 reason)
  if(NOT code EQUAL 0)
    file(REMOVE "${archive}")
    message(FATAL_ERROR ${_smc_nanoflann_help}
      "\nSPARSEMOCAP_ALLOW_DOWNLOADS is ON, so the build tried to download it, and that failed: "
      "${reason} (${url}).")
  endif()
  file(SHA256 "${archive}" actual)
  if(NOT actual STREQUAL sha256)
    file(REMOVE "${archive}")
    message(FATAL_ERROR ${_smc_nanoflann_help}
      "\nThe downloaded ${url} has SHA-256 ${actual}, expected ${sha256}; it was deleted.")
  endif()
  file(REMOVE_RECURSE "${unpacked}" "${unpacked}.tmp")
  file(ARCHIVE_EXTRACT INPUT "${archive}" DESTINATION "${unpacked}.tmp")
  file(RENAME "${unpacked}.tmp/nanoflann-${version}" "${unpacked}")
  file(REMOVE_RECURSE "${unpacked}.tmp")
  set(${out_include_dir} "${unpacked}/include" PARENT_SCOPE)
endfunction()

find_package(nanoflann 1.4 CONFIG QUIET)
if(nanoflann_FOUND)
  message(STATUS "sparsemocap: nanoflann ${nanoflann_VERSION} from ${nanoflann_DIR}")
elseif(SPARSEMOCAP_ALLOW_DOWNLOADS)
  _smc_fetch_nanoflann(_smc_nanoflann_include)
  add_library(nanoflann_fetched INTERFACE)
  target_include_directories(nanoflann_fetched INTERFACE "${_smc_nanoflann_include}")
  add_library(nanoflann::nanoflann ALIAS nanoflann_fetched)
else()
  message(FATAL_ERROR ${_smc_nanoflann_help} "\nDownloads are off (SPARSEMOCAP_ALLOW_DOWNLOADS=OFF).")
endif()

if(SPARSEMOCAP_BUILD_TESTS)
  find_package(GTest CONFIG QUIET)
  if(NOT GTest_FOUND)
    find_package(GTest QUIET)
  endif()
  if(NOT GTest_FOUND)
    if(SPARSEMOCAP_ALLOW_DOWNLOADS)
      FetchContent_Declare(googletest
        GIT_REPOSITORY https://github.com/google/googletest.git
        GIT_TAG v1.13.0)
      set(INSTALL_GTEST OFF CACHE BOOL "" FORCE)
      FetchContent_MakeAvailable(googletest)
    else()
      message(FATAL_ERROR "GoogleTest (for the C++ tests) not found and SPARSEMOCAP_ALLOW_DOWNLOADS is OFF: "
                          "install libgtest-dev (Debian), googletest (Homebrew) or gtest (conda-forge), "
                          "or configure with -DSPARSEMOCAP_BUILD_TESTS=OFF")
    endif()
  endif()
endif()

if(SPARSEMOCAP_BUILD_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
endif()
