// Board support for QEMU's mps2-an386 (Cortex-M4): Arm semihosting (the
// host's files and exit codes; the emulated board's stand-in for a debug
// probe, its flash chip and its TRNG), the CMSDK UART0 at 0x40004000 (the
// device link), SysTick as a 64-bit counter of processor clocks (with QEMU's
// -icount shift=0, of instructions), and stack painting. Platform code: no
// heap, no floating point.
#pragma once

#include <cstddef>
#include <cstdint>

namespace fh::mps2 {

// Each image's entry point, called after reset (startup.cpp); QEMU exits with
// its return value. (C++ does not let startup code call main.)
int app_main();

// --- semihosting (bkpt 0xAB; QEMU -semihosting-config enable=on,target=native)
enum OpenMode : int { kReadBinary = 1, kUpdateBinary = 3, kWriteBinary = 5, kCreateUpdateBinary = 7 };
int sh_open(const char* path, OpenMode mode);  // a handle, or -1
bool sh_close(int handle);
bool sh_read(int handle, void* out, size_t n);         // all n bytes, or false
size_t sh_read_some(int handle, void* out, size_t n);  // bytes read (0 at end of file)
bool sh_write(int handle, const void* data, size_t n);
bool sh_seek(int handle, size_t offset);
long sh_length(int handle);  // -1 on error
// The arguments QEMU passes (-semihosting-config arg=...): argv[0] first.
// Splits at spaces into buf (cap bytes); returns argc (at most max_args), 0 on error.
int sh_arguments(char* buf, size_t cap, const char** argv, int max_args);
// QEMU ends with this exit code (SYS_EXIT_EXTENDED).
[[noreturn]] void sh_exit(int code);

// Text on QEMU's semihosting console (its stderr).
void print(const char* text);
void print_uint(uint64_t v);

// --- CMSDK APB UART0: the device link.
void uart_init();
bool uart_read(uint8_t* byte);  // a received byte, if any (does not wait)
void uart_write(const uint8_t* data, size_t n);  // waits for room

// --- SysTick on the processor clock, extended to 64 bits by its interrupt.
void counter_start();
uint64_t counter_now();
// Milliseconds since counter_start (the device's uptime).
uint64_t uptime_ms();

// --- the main stack (mps2.ld: __stack_bottom .. __stack_top), painted at reset.
// Paint the unused part again (below the caller's frame, minus a margin).
void stack_repaint();
// Bytes of the stack touched since the last paint (from the top down).
size_t stack_high_water();
// Bytes from the top to the caller's stack pointer: an entry point called
// next uses stack_high_water() - stack_depth() (measured at the call site).
size_t stack_depth();

}  // namespace fh::mps2
