# fiberhand firmware: the fixed-point pipeline. Target "host" = x86-64 build
# with GoogleTest tests (ctest). Libraries are built with -mgeneral-regs-only
# on x86, so any floating point in them is a compile error; tests may use
# double as their oracle.
cmake_minimum_required(VERSION 3.20)
# The firmware's version: written here only (common/build_info.hpp carries it
# and the build's git revision into DeviceInfo and every program's --version).
# 0.2.0: DeviceInfo's calibration state, the event log (GetLog), counters since boot.
project(fiberhand_firmware VERSION 0.2.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

set(FH_WARNINGS -Wall -Wextra -Wpedantic -Wconversion -Wsign-conversion -Wshadow
    -Wold-style-cast -Wcast-qual -Wnull-dereference -Wdouble-promotion -Werror)
set(FH_FIRMWARE_FLAGS -fno-exceptions -fno-rtti ${FH_WARNINGS})

# Sanitizer builds, each in its own build directory (firmware/README.md,
# "Fuzzing and sanitizers"): FH_SANITIZE runs the GoogleTest suite under ASan
# + UBSan; FH_FUZZ (clang) adds the libFuzzer targets of fuzz/ and
# instruments every library for coverage.
option(FH_SANITIZE "build with -fsanitize=address,undefined" OFF)
option(FH_FUZZ "build the libFuzzer targets in fuzz/ (clang, ASan + UBSan)" OFF)
# UBSan's vptr check needs RTTI, which the firmware is built without.
if(FH_SANITIZE OR FH_FUZZ)
  set(FH_SAN -fsanitize=address,undefined -fno-sanitize=vptr -fno-sanitize-recover=all)
  add_compile_options(${FH_SAN} -fno-omit-frame-pointer)
  add_link_options(${FH_SAN})
endif()
if(FH_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

# The no-float guard is gcc's: clang accepts -mgeneral-regs-only on x86 but
# lowers floating point to soft-float calls instead of refusing it, so the
# clang fuzz build goes without it (the default build keeps the guard).
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64" AND NOT FH_FUZZ)
  set(FH_NO_FLOAT -mgeneral-regs-only)
  # Prove the guard works: floating-point code must not compile with it.
  include(CheckCXXSourceCompiles)
  set(CMAKE_REQUIRED_FLAGS -mgeneral-regs-only)
  check_cxx_source_compiles("double f(double x) { return x * 1.5; } int main() { return 0; }"
                            FH_FLOAT_SLIPS_THROUGH)
  unset(CMAKE_REQUIRED_FLAGS)
  if(FH_FLOAT_SLIPS_THROUGH)
    message(FATAL_ERROR "-mgeneral-regs-only does not reject floating point on this compiler")
  endif()
endif()

add_library(fh_numerics STATIC numerics/fixed_math.cpp numerics/kabsch.cpp)
target_include_directories(fh_numerics PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(fh_numerics PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

add_library(fh_common STATIC common/crc32.cpp)
target_include_directories(fh_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(fh_common PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

# The version and the source revision (common/build_info.hpp): regenerated on
# every build, rewritten only when the revision changes. Outside a git
# checkout (a tarball) the build id is "unknown".
find_program(FH_GIT git)
set(FH_BUILD_INFO_CPP ${CMAKE_CURRENT_BINARY_DIR}/build_info/build_info.cpp)
add_custom_target(fh_build_info_gen
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR} -DOUT=${FH_BUILD_INFO_CPP}
          -DVERSION=${PROJECT_VERSION} "-DGIT=${FH_GIT}"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/common/build_info.cmake
  BYPRODUCTS ${FH_BUILD_INFO_CPP}
  COMMENT "firmware build id (git describe)"
  VERBATIM)
add_library(fh_build_info STATIC ${FH_BUILD_INFO_CPP})
add_dependencies(fh_build_info fh_build_info_gen)
target_include_directories(fh_build_info PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(fh_build_info PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

add_library(fh_registration STATIC registration/tunnel_table.cpp registration/curvature.cpp
            registration/upsample.cpp registration/register.cpp registration/tracker.cpp)
target_link_libraries(fh_registration PUBLIC fh_numerics fh_common)
target_compile_options(fh_registration PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

add_library(fh_shape STATIC shape/grating_curvature.cpp shape/bishop.cpp shape/fill.cpp
            shape/reconstruct.cpp)
target_link_libraries(fh_shape PUBLIC fh_numerics)
target_compile_options(fh_shape PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

add_library(fh_handmodel STATIC handmodel/forward.cpp)
target_link_libraries(fh_handmodel PUBLIC fh_numerics)
target_compile_options(fh_handmodel PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

add_library(fh_ik STATIC ik/ik.cpp)
target_link_libraries(fh_ik PUBLIC fh_handmodel)
target_compile_options(fh_ik PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

# The device link's messages: proto/fiberhand/v1/device.proto -> C by Debian's
# nanopb generator at build time, linked with Debian's nanopb runtime.
find_program(NANOPB_GENERATOR nanopb_generator.py REQUIRED)
if(FH_MCU)
  # The MCU build compiles nanopb's runtime and mbedtls' SHA-256 from Debian's
  # source packages (platform/mps2/deps.cmake).
  include(platform/mps2/deps.cmake)
else()
  find_package(nanopb CONFIG REQUIRED)
endif()
set(FH_PROTO_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../proto)
set(FH_PB_OUT ${CMAKE_CURRENT_BINARY_DIR}/proto)
add_custom_command(
  OUTPUT ${FH_PB_OUT}/fiberhand/v1/device.pb.c ${FH_PB_OUT}/fiberhand/v1/device.pb.h
  COMMAND ${CMAKE_COMMAND} -E make_directory ${FH_PB_OUT}
  COMMAND ${NANOPB_GENERATOR} -q -I ${FH_PROTO_DIR} -f ${FH_PROTO_DIR}/fiberhand/v1/device.options
          -D ${FH_PB_OUT} fiberhand/v1/device.proto
  WORKING_DIRECTORY ${FH_PROTO_DIR}
  DEPENDS ${FH_PROTO_DIR}/fiberhand/v1/device.proto ${FH_PROTO_DIR}/fiberhand/v1/device.options)
add_library(fh_proto STATIC ${FH_PB_OUT}/fiberhand/v1/device.pb.c)
target_include_directories(fh_proto PUBLIC ${FH_PB_OUT})
target_link_libraries(fh_proto PUBLIC nanopb::protobuf-nanopb-static)
target_compile_options(fh_proto PRIVATE ${FH_NO_FLOAT})

# SHA-256 for the factory unlock and the calibration's factory digest: Debian's
# libmbedtls-dev on x86 (the MCU build compiles its sources).
if(NOT FH_MCU)
  find_path(MBEDTLS_INCLUDE_DIR mbedtls/sha256.h REQUIRED)
  find_library(MBEDCRYPTO_LIBRARY NAMES libmbedcrypto.a mbedcrypto REQUIRED)
endif()

# The device: the calibration record, the factory unlock, the command handler.
add_library(fh_device STATIC device/calibration.cpp device/device.cpp device/unlock.cpp
            device/link_server.cpp)
target_include_directories(fh_device SYSTEM PUBLIC ${MBEDTLS_INCLUDE_DIR})
target_link_libraries(fh_device PUBLIC fh_proto fh_pipeline fh_store fh_link ${MBEDCRYPTO_LIBRARY})
target_compile_options(fh_device PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

add_library(fh_link STATIC link/frame.cpp)
target_link_libraries(fh_link PUBLIC fh_common)
target_compile_options(fh_link PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

add_library(fh_store STATIC store/store.cpp store/event_log.cpp)
target_link_libraries(fh_store PUBLIC fh_common)
target_compile_options(fh_store PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

add_library(fh_pipeline STATIC pipeline/pipeline.cpp)
target_link_libraries(fh_pipeline PUBLIC fh_registration fh_shape fh_ik)
target_compile_options(fh_pipeline PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

# The Cortex-M board (platform/mps2/README.md): its images instead of the x86
# programs and tests.
if(FH_MCU)
  add_subdirectory(platform/mps2)
  return()
endif()

# The x86 device's file-backed flash (platform code: stdio).
add_library(fh_platform_x86 STATIC platform/x86/file_flash.cpp)
target_link_libraries(fh_platform_x86 PUBLIC fh_store)
target_compile_options(fh_platform_x86 PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

# The device's USB descriptors and control requests (usb/README.md), and the
# same code behind a C ABI for the HIL tests' emulated USB device
# (hil_tests/usb_emulator/): libfh_usb_x86.so, platform code.
add_library(fh_usb STATIC usb/usb_device.cpp)
target_include_directories(fh_usb PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
set_target_properties(fh_usb PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_compile_options(fh_usb PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})
add_library(fh_usb_x86 SHARED platform/x86/usb_control.cpp)
target_link_libraries(fh_usb_x86 PRIVATE fh_usb)
set_target_properties(fh_usb_x86 PROPERTIES CXX_VISIBILITY_PRESET hidden)
target_compile_options(fh_usb_x86 PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

# The x86 pipeline over a recorded session (fiberhand replay): platform code.
add_executable(fh_replay replay/replay_main.cpp)
target_link_libraries(fh_replay PRIVATE fh_pipeline fh_build_info)
target_compile_options(fh_replay PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

# The x86 device process (platform code: POSIX sockets): fiberhand-fw-sim.
add_executable(fiberhand-fw-sim platform/x86/device_main.cpp)
target_link_libraries(fiberhand-fw-sim PRIVATE fh_device fh_platform_x86 fh_build_info)
target_compile_options(fiberhand-fw-sim PRIVATE ${FH_FIRMWARE_FLAGS} ${FH_NO_FLOAT})

# Benchmark program (make bench, tools/bench/bench.py); not a test.
add_executable(fh_bench bench/bench_stages.cpp)
target_link_libraries(fh_bench PRIVATE fh_registration fh_shape fh_ik fh_build_info)
target_compile_options(fh_bench PRIVATE ${FH_WARNINGS})

enable_testing()
find_package(GTest REQUIRED)
# Eigen (Debian's libeigen3-dev) for the tests' floating-point policies; the
# fixed-point libraries do not use its decompositions.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)

add_executable(fh_tests tests/test_fixed.cpp tests/test_fixed_math.cpp tests/test_kabsch.cpp
               tests/test_tunnel_table.cpp tests/test_curvature.cpp tests/test_upsample.cpp
               tests/test_register.cpp tests/test_register_golden.cpp
               tests/test_tracker.cpp tests/test_shape_golden.cpp
               tests/test_bishop_golden.cpp tests/test_fk_golden.cpp tests/test_ik_golden.cpp
               tests/test_ik_policy.cpp tests/test_pipeline.cpp tests/test_link.cpp
               tests/test_store.cpp tests/test_proto.cpp tests/test_calibration.cpp
               tests/test_device.cpp tests/test_unlock.cpp tests/test_event_log.cpp
               tests/test_build_info.cpp tests/no_heap.cpp)
target_link_libraries(fh_tests PRIVATE fh_pipeline fh_link fh_store fh_platform_x86 fh_proto
                      fh_device fh_build_info Eigen3::Eigen GTest::gtest_main)
target_compile_options(fh_tests PRIVATE ${FH_WARNINGS})
target_compile_definitions(fh_tests PRIVATE FH_GOLDEN_DIR="${CMAKE_CURRENT_SOURCE_DIR}/tests/golden"
                           FH_PROJECT_VERSION="${PROJECT_VERSION}" EIGEN_NO_MALLOC)
include(GoogleTest)
gtest_discover_tests(fh_tests)

add_executable(fh_usb_tests tests/test_usb.cpp tests/no_heap.cpp)
target_link_libraries(fh_usb_tests PRIVATE fh_usb GTest::gtest_main)
target_compile_options(fh_usb_tests PRIVATE ${FH_WARNINGS})
gtest_discover_tests(fh_usb_tests)

if(FH_FUZZ)
  add_subdirectory(fuzz)
endif()
