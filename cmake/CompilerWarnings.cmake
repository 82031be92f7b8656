# sparsemocap_set_warnings(<target>): the warning flags the project builds with.
function(sparsemocap_set_warnings target)
  if(MSVC)
    target_compile_options(${target} PRIVATE /W4)
  else()
    target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion
                                              -Wno-sign-conversion)
  endif()
endfunction()
