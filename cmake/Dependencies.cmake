# Dependency lookup: find an installed package first, fetch it only when
# allowed (SPARSEMOCAP_ALLOW_DOWNLOADS, which CI turns off).
include(FetchContent)

# nanoflann: Debian's libnanoflann-dev 1.4.3 installs a config that reports
# 1.4.2, hence "1.4". It is a PRIVATE dependency of sparsemocap_core.
find_package(nanoflann 1.4 CONFIG QUIET)
if(nanoflann_FOUND)
  message(STATUS "sparsemocap: nanoflann ${nanoflann_VERSION} from ${nanoflann_DIR}")
elseif(SPARSEMOCAP_ALLOW_DOWNLOADS)
  message(STATUS "sparsemocap: nanoflann not found, fetching v1.7.0")
  # Pinned by the SHA-256 of the release archive (the same pin Homebrew's
  # formula uses), which fixes the content as firmly as a commit id.
  FetchContent_Declare(nanoflann
    URL https://github.com/jlblancoc/nanoflann/archive/refs/tags/v1.7.0.tar.gz
    URL_HASH SHA256=5e0b05a209aa61e0b0377bcad8b6978862b17f096f67dbab1630ec9593aa075d
    SOURCE_SUBDIR include)  # headers only; its own CMakeLists must not run
  FetchContent_MakeAvailable(nanoflann)
  add_library(nanoflann_fetched INTERFACE)
  target_include_directories(nanoflann_fetched INTERFACE "${nanoflann_SOURCE_DIR}/include")
  add_library(nanoflann::nanoflann ALIAS nanoflann_fetched)
else()
  message(FATAL_ERROR "nanoflann not found and SPARSEMOCAP_ALLOW_DOWNLOADS is OFF: "
                      "install libnanoflann-dev (Debian) or allow downloads")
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
      message(FATAL_ERROR "GoogleTest not found and SPARSEMOCAP_ALLOW_DOWNLOADS is OFF: install libgtest-dev")
    endif()
  endif()
endif()

if(SPARSEMOCAP_BUILD_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
endif()
