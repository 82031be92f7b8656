# Install the C++ library, its public headers and a CMake package so that
# find_package(sparsemocap CONFIG) gives sparsemocap::core.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

install(TARGETS sparsemocap_core EXPORT sparsemocapTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/cpp/include/sparsemocap
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})

set(_smc_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/sparsemocap)
install(EXPORT sparsemocapTargets NAMESPACE sparsemocap:: DESTINATION ${_smc_cmake_dir})
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/sparsemocapConfig.cmake.in
  ${PROJECT_BINARY_DIR}/sparsemocapConfig.cmake INSTALL_DESTINATION ${_smc_cmake_dir})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/sparsemocapConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/sparsemocapConfig.cmake
              ${PROJECT_BINARY_DIR}/sparsemocapConfigVersion.cmake
        DESTINATION ${_smc_cmake_dir})
