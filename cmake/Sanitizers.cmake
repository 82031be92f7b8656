# SPARSEMOCAP_SANITIZERS=ON instruments everything built after this point with
# AddressSanitizer and UndefinedBehaviorSanitizer (CI runs the C++ tests so).
if(SPARSEMOCAP_SANITIZERS)
  if(MSVC)
    message(FATAL_ERROR "SPARSEMOCAP_SANITIZERS is supported with GCC and Clang only")
  endif()
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()
