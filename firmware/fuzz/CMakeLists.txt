# libFuzzer targets (FH_FUZZ=ON; firmware/README.md, "Fuzzing and sanitizers"):
# clang's -fsanitize=fuzzer on top of the ASan + UBSan the FH_FUZZ build gives
# every library. fh_fuzz_seeds writes their seed inputs from the goldens.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "FH_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
endif()
find_package(ZLIB REQUIRED)  # zlib's crc32: the oracle's CRC, apart from common/crc32

foreach(target fuzz_frame fuzz_calibration fuzz_device_command)
  add_executable(${target} ${target}.cpp)
  target_compile_options(${target} PRIVATE ${FH_WARNINGS})
  target_link_options(${target} PRIVATE -fsanitize=fuzzer)
endforeach()
target_link_libraries(fuzz_frame PRIVATE fh_link ZLIB::ZLIB)
target_link_libraries(fuzz_calibration PRIVATE fh_device ZLIB::ZLIB)
target_link_libraries(fuzz_device_command PRIVATE fh_device)
target_compile_definitions(fuzz_device_command PRIVATE
                           FH_GOLDEN_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../tests/golden")

add_executable(fh_fuzz_seeds make_seeds.cpp)
target_link_libraries(fh_fuzz_seeds PRIVATE fh_device)
target_compile_options(fh_fuzz_seeds PRIVATE ${FH_WARNINGS})
