# Other stacks include duet's headers under their own -Werror: this consumer
# instantiates every public template with the strict warning set, as an error.
cmake_minimum_required(VERSION 3.25)
project(duet_strict_consumer LANGUAGES CXX)

set(CONSUMER_DUET_SOURCE_DIR "" CACHE PATH "duet's source tree")
add_subdirectory(${CONSUMER_DUET_SOURCE_DIR} duet)

add_library(strict_consumer OBJECT main.cpp)
target_link_libraries(strict_consumer PRIVATE duet::duet)
target_compile_options(strict_consumer PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Werror)
