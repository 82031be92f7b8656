# SPARSEMOCAP_FUZZ=ON: everything built after this point gets libFuzzer's
# coverage instrumentation and ASan/UBSan (a sanitizer report aborts, so the
# fuzzer records it as a crash). Included from the top CMakeLists.txt before
# the library, so the library itself is instrumented.
add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all
                    -fno-omit-frame-pointer -g)
add_link_options(-fsanitize=address,undefined)
