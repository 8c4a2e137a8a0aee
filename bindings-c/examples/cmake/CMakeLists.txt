# A CMake consumer of the installed haptix package: the C examples against the shared library, the
# wall loop against the static one, and the C++ wall loop.
#
#   cmake -S bindings-c/examples/cmake -B build -DCMAKE_PREFIX_PATH=<prefix> && cmake --build build
cmake_minimum_required(VERSION 3.16)
project(haptix_consumer C CXX)

find_package(haptix 0.1 REQUIRED)

set(EX "${CMAKE_CURRENT_SOURCE_DIR}/..")
add_executable(list_devices "${EX}/list_devices.c")
target_link_libraries(list_devices PRIVATE haptix::haptix)
add_executable(needle "${EX}/needle.c")
target_link_libraries(needle PRIVATE haptix::haptix)
add_executable(wall_static "${EX}/wall.c")
target_link_libraries(wall_static PRIVATE haptix::haptix_static)
add_executable(wall_cpp "${EX}/wall.cpp")
target_link_libraries(wall_cpp PRIVATE haptix::haptix)
set_target_properties(list_devices needle wall_static PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON)
set_target_properties(wall_cpp PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON)
