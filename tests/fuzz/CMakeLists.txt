# libFuzzer targets; configure with the "fuzz" preset (clang).
add_executable(fuzz_urdf_loader fuzz_urdf_loader.cpp)
target_link_libraries(fuzz_urdf_loader PRIVATE duet::duet)
target_compile_options(fuzz_urdf_loader PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined)
target_link_options(fuzz_urdf_loader PRIVATE -fsanitize=fuzzer,address,undefined)
