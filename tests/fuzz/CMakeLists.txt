# libFuzzer targets; configure with the "fuzz" preset (clang).
add_executable(fuzz_urdf_loader fuzz_urdf_loader.cpp)
target_link_libraries(fuzz_urdf_loader PRIVATE duet::duet)
target_compile_options(fuzz_urdf_loader PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined)
target_link_options(fuzz_urdf_loader PRIVATE -fsanitize=fuzzer,address,undefined)

# The clouds' wire decoder (examples/perception/cloud_codec.hpp, libzstd).
find_package(zstd REQUIRED)
add_executable(fuzz_cloud_decoder fuzz_cloud_decoder.cpp)
target_link_libraries(fuzz_cloud_decoder PRIVATE duet::duet zstd::libzstd_shared)
target_include_directories(fuzz_cloud_decoder PRIVATE "${PROJECT_SOURCE_DIR}/examples")
target_compile_options(fuzz_cloud_decoder PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined)
target_link_options(fuzz_cloud_decoder PRIVATE -fsanitize=fuzzer,address,undefined)
