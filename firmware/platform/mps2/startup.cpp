// Reset and exceptions of the Cortex-M4: the vector table at address 0 (where
// mps2-an386 boots), .data copied from its load address, .bss zeroed, the
// stack painted (board.hpp's high-water mark), C++ static constructors, then
// the image's app_main; its return value and every fault end QEMU with an exit code
// (0 only from an app_main that succeeded; a fault is 4).
#include <cstdint>

#include "platform/mps2/board.hpp"

extern "C" {
extern uint32_t __data_start[], __data_end[], __data_load[];
extern uint32_t __bss_start[], __bss_end[];
extern uint32_t __stack_top[];
extern void (*__init_array_start[])();
extern void (*__init_array_end[])();
void Reset_Handler();
void SysTick_Handler();
void Fault_Handler();

// The MCU never unloads: static destructors are not registered (nothing ends
// but by reset), and the pure-virtual hook is a programming error.
void* __dso_handle = nullptr;
int __cxa_atexit(void (*)(void*), void*, void*) { return 0; }
void __cxa_pure_virtual() { Fault_Handler(); }
}

namespace {

constexpr int kFaultExit = 4;
using Handler = void (*)();

}  // namespace

// Core exceptions only: no peripheral interrupt is enabled.
__attribute__((section(".isr_vector"), used)) const Handler g_vectors[16] = {
    reinterpret_cast<Handler>(__stack_top),
    Reset_Handler,
    Fault_Handler,  // NMI
    Fault_Handler,  // HardFault
    Fault_Handler,  // MemManage
    Fault_Handler,  // BusFault
    Fault_Handler,  // UsageFault
    nullptr, nullptr, nullptr, nullptr,
    Fault_Handler,  // SVCall
    Fault_Handler,  // DebugMonitor
    nullptr,
    Fault_Handler,  // PendSV
    SysTick_Handler,
};

extern "C" void Fault_Handler() {
  fh::mps2::print("mps2: fault\n");
  fh::mps2::sh_exit(kFaultExit);
}

extern "C" void Reset_Handler() {
  // Sizes come from the linker script; the loops end at its symbols.
  for (uint32_t *src = __data_load, *dst = __data_start; dst < __data_end;) *dst++ = *src++;
  for (uint32_t* p = __bss_start; p < __bss_end; ++p) *p = 0;
  fh::mps2::stack_repaint();
  for (void (**f)() = __init_array_start; f < __init_array_end; ++f) (*f)();
  fh::mps2::sh_exit(fh::mps2::app_main());
}
