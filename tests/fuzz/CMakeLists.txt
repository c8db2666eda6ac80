# firn_fuzz_scene: libFuzzer on firn::parse_scene and its --set overrides (fuzz_scene.cpp says
# how an input is read). clang only; build and run, e.g. with the sanitizers:
#   CC=clang CXX=clang++ cmake -S . -B build-fuzz -DFIRN_FUZZ=ON -DFIRN_SANITIZE=address,undefined \
#       -DFIRN_BUILD_TESTS=OFF -DCMAKE_BUILD_TYPE=RelWithDebInfo
#   cmake --build build-fuzz --target firn_fuzz_scene
#   mkdir -p /tmp/corpus && cp inputs/*.toml tests/bad_inputs/*.toml tests/fuzz/seeds/* /tmp/corpus/
#   build-fuzz/tests/fuzz/firn_fuzz_scene -dict=tests/fuzz/scene.dict -max_total_time=60 /tmp/corpus
# (.ci/run does this in a temporary directory). A crash leaves crash-* / timeout-* / oom-* files;
# replay one with: build-fuzz/tests/fuzz/firn_fuzz_scene crash-...
add_executable(firn_fuzz_scene fuzz_scene.cpp)
target_link_libraries(firn_fuzz_scene PRIVATE firn_scene)
target_compile_options(firn_fuzz_scene PRIVATE -Wall -Wextra)
target_link_options(firn_fuzz_scene PRIVATE -fsanitize=fuzzer)
