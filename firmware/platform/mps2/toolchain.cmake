# Cross build for QEMU's mps2-an386 (Cortex-M4) with Debian's arm-none-eabi
# toolchain (gcc-arm-none-eabi, libnewlib-arm-none-eabi,
# libstdc++-arm-none-eabi-dev):
#   cmake -S firmware -B build/firmware-mps2 \
#     -DCMAKE_TOOLCHAIN_FILE=firmware/platform/mps2/toolchain.cmake -DCMAKE_BUILD_TYPE=Release
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_CXX_COMPILER arm-none-eabi-g++)
set(CMAKE_ASM_COMPILER arm-none-eabi-gcc)
# No FPU in use: the pipeline is integer-only (soft-float ABI, so a stray
# float would show as an __aeabi_f*/d* call, which the image check refuses).
# -fno-short-enums: int-sized enums as on x86 (nanopb's message structs have
# the same layout, and device/calibration.cpp reads an enum field as int32);
# the link does not pass enums to newlib, so its small-enum objects are fine.
set(FH_MCU_FLAGS "-mcpu=cortex-m4 -mthumb -mfloat-abi=soft -fno-short-enums -ffunction-sections -fdata-sections -fstack-usage")
set(CMAKE_C_FLAGS_INIT "${FH_MCU_FLAGS}")
set(CMAKE_CXX_FLAGS_INIT "${FH_MCU_FLAGS} -fno-exceptions -fno-rtti -fno-threadsafe-statics")
set(CMAKE_EXE_LINKER_FLAGS_INIT "-nostartfiles --specs=nano.specs -Wl,--gc-sections -Wl,--no-enum-size-warning")
# -O2, not CMake's -O3: unrolling grows the image toward the 192 KiB flash budget.
set(CMAKE_C_FLAGS_RELEASE_INIT "-O2 -DNDEBUG")
set(CMAKE_CXX_FLAGS_RELEASE_INIT "-O2 -DNDEBUG")
# The compiler checks link a bare program, which needs no startup of ours.
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(FH_MCU ON)
