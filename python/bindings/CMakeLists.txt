# The Python extension sparsemocap._core: a separate target that links the
# C++ library. Bindings convert arrays and map exceptions; no logic here.
file(GLOB _smc_bind_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.cpp")
pybind11_add_module(_core MODULE ${_smc_bind_sources})
target_link_libraries(_core PRIVATE sparsemocap::core)
target_compile_definitions(_core PRIVATE SPARSEMOCAP_MODULE_NAME=_core)
install(TARGETS _core LIBRARY DESTINATION sparsemocap COMPONENT python)
