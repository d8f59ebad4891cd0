# Packaging tests: a tiny consumer builds against duet once through
# find_package(duet) on an install into a temporary prefix, and once
# through add_subdirectory.
set(prefix "${CMAKE_CURRENT_BINARY_DIR}/prefix")
set(consumer "${CMAKE_CURRENT_SOURCE_DIR}/consumer")

add_test(NAME packaging_install
         COMMAND ${CMAKE_COMMAND} --install ${PROJECT_BINARY_DIR} --prefix ${prefix})
set_tests_properties(packaging_install PROPERTIES FIXTURES_SETUP duet_installed)

add_test(NAME packaging_find_package
         COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${consumer} ${CMAKE_CURRENT_BINARY_DIR}/find_package
                 --build-generator ${CMAKE_GENERATOR}
                 --build-options -DCMAKE_PREFIX_PATH=${prefix} -DCMAKE_BUILD_TYPE=Release
                 --test-command consumer)
set_tests_properties(packaging_find_package PROPERTIES FIXTURES_REQUIRED duet_installed)

add_test(NAME packaging_add_subdirectory
         COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${consumer} ${CMAKE_CURRENT_BINARY_DIR}/add_subdirectory
                 --build-generator ${CMAKE_GENERATOR}
                 --build-options -DCONSUMER_DUET_SOURCE_DIR=${PROJECT_SOURCE_DIR} -DCMAKE_BUILD_TYPE=Release
                 --test-command consumer)

# The strict consumer: every public template instantiated under
# -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Werror, with this build's
# compiler and with clang 19 when it is installed.
set(strict "${CMAKE_CURRENT_SOURCE_DIR}/strict")
add_test(NAME packaging_strict_warnings
         COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${strict} ${CMAKE_CURRENT_BINARY_DIR}/strict
                 --build-generator ${CMAKE_GENERATOR}
                 --build-options -DCONSUMER_DUET_SOURCE_DIR=${PROJECT_SOURCE_DIR} -DCMAKE_BUILD_TYPE=Release
                                 -DCMAKE_CXX_COMPILER=${CMAKE_CXX_COMPILER})
find_program(DUET_CLANG_FOR_STRICT clang++-19)
if(DUET_CLANG_FOR_STRICT)
  add_test(NAME packaging_strict_warnings_clang
           COMMAND ${CMAKE_CTEST_COMMAND} --build-and-test ${strict} ${CMAKE_CURRENT_BINARY_DIR}/strict_clang
                   --build-generator ${CMAKE_GENERATOR}
                   --build-options -DCONSUMER_DUET_SOURCE_DIR=${PROJECT_SOURCE_DIR} -DCMAKE_BUILD_TYPE=Release
                                   -DCMAKE_CXX_COMPILER=${DUET_CLANG_FOR_STRICT})
endif()
