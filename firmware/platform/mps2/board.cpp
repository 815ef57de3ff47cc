#include "platform/mps2/board.hpp"

extern "C" uint32_t __stack_bottom[];
extern "C" uint32_t __stack_top[];

namespace fh::mps2 {
namespace {

// Arm semihosting operations (Semihosting for AArch32 and AArch64, 2.0).
constexpr uint32_t kSysOpen = 0x01;
constexpr uint32_t kSysClose = 0x02;
constexpr uint32_t kSysWrite0 = 0x04;
constexpr uint32_t kSysWrite = 0x05;
constexpr uint32_t kSysRead = 0x06;
constexpr uint32_t kSysSeek = 0x0A;
constexpr uint32_t kSysFlen = 0x0C;
constexpr uint32_t kSysGetCmdline = 0x15;
constexpr uint32_t kSysExitExtended = 0x20;
constexpr uint32_t kAdpStoppedApplicationExit = 0x20026;

int32_t semihost(uint32_t op, const void* block) {
  register uint32_t r0 __asm__("r0") = op;
  register const void* r1 __asm__("r1") = block;
  __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return static_cast<int32_t>(r0);
}

uint32_t word(const void* p) { return static_cast<uint32_t>(reinterpret_cast<uintptr_t>(p)); }

size_t length_of(const char* s) {
  size_t n = 0;
  while (s[n] != '\0') ++n;
  return n;
}

// CMSDK APB UART (ARM DDI 0479): DATA, STATE (bit 0 TX full, bit 1 RX full),
// CTRL (bit 0 TX enable, bit 1 RX enable), INTSTATUS, BAUDDIV.
struct CmsdkUart {
  volatile uint32_t data;
  volatile uint32_t state;
  volatile uint32_t ctrl;
  volatile uint32_t intstatus;
  volatile uint32_t bauddiv;
};
constexpr uintptr_t kUart0 = 0x40004000;
constexpr uint32_t kTxFull = 1U << 0;
constexpr uint32_t kRxFull = 1U << 1;
constexpr uint32_t kSysClockHz = 25'000'000;  // AN386's SYSCLK
constexpr uint32_t kBaud = 921'600;

CmsdkUart& uart() { return *reinterpret_cast<CmsdkUart*>(kUart0); }

// SysTick (ARMv7-M ARM B3.3): CSR bit 0 enable, 1 interrupt, 2 processor clock.
constexpr uintptr_t kSysTick = 0xE000E010;
struct SysTickRegs {
  volatile uint32_t csr;
  volatile uint32_t rvr;
  volatile uint32_t cvr;
  volatile uint32_t calib;
};
SysTickRegs& systick() { return *reinterpret_cast<SysTickRegs*>(kSysTick); }
constexpr uint32_t kReload = 0x00FFFFFF;  // 24 bits
volatile uint32_t g_wraps = 0;

constexpr uint32_t kPaint = 0xC0FFEE11;
constexpr size_t kRepaintMarginWords = 64;  // the caller's own frame and this function's

}  // namespace

int sh_open(const char* path, OpenMode mode) {
  const uint32_t block[3] = {word(path), static_cast<uint32_t>(mode),
                             static_cast<uint32_t>(length_of(path))};
  return semihost(kSysOpen, block);
}

bool sh_close(int handle) {
  const uint32_t block[1] = {static_cast<uint32_t>(handle)};
  return semihost(kSysClose, block) == 0;
}

size_t sh_read_some(int handle, void* out, size_t n) {
  const uint32_t block[3] = {static_cast<uint32_t>(handle), word(out), static_cast<uint32_t>(n)};
  const int32_t left = semihost(kSysRead, block);  // bytes not read
  if (left < 0 || static_cast<size_t>(left) > n) return 0;
  return n - static_cast<size_t>(left);
}

bool sh_read(int handle, void* out, size_t n) {
  auto* p = static_cast<uint8_t*>(out);
  size_t got = 0;
  // Bounded: each round reads at least one byte or stops.
  for (size_t round = 0; round < n && got < n; ++round) {
    const size_t k = sh_read_some(handle, p + got, n - got);
    if (k == 0) return false;
    got += k;
  }
  return got == n;
}

bool sh_write(int handle, const void* data, size_t n) {
  const uint32_t block[3] = {static_cast<uint32_t>(handle), word(data), static_cast<uint32_t>(n)};
  return semihost(kSysWrite, block) == 0;  // bytes not written
}

bool sh_seek(int handle, size_t offset) {
  const uint32_t block[2] = {static_cast<uint32_t>(handle), static_cast<uint32_t>(offset)};
  return semihost(kSysSeek, block) == 0;
}

long sh_length(int handle) {
  const uint32_t block[1] = {static_cast<uint32_t>(handle)};
  return semihost(kSysFlen, block);
}

int sh_arguments(char* buf, size_t cap, const char** argv, int max_args) {
  uint32_t block[2] = {word(buf), static_cast<uint32_t>(cap)};
  if (cap == 0 || semihost(kSysGetCmdline, block) != 0) return 0;
  const size_t n = block[1] < cap ? block[1] : cap - 1;
  buf[n] = '\0';
  int argc = 0;
  bool in_word = false;
  for (size_t i = 0; i < n; ++i) {
    if (buf[i] == ' ') {
      buf[i] = '\0';
      in_word = false;
    } else if (!in_word) {
      if (argc == max_args) return 0;
      argv[argc++] = buf + i;
      in_word = true;
    }
  }
  return argc;
}

void sh_exit(int code) {
  const uint32_t block[2] = {kAdpStoppedApplicationExit, static_cast<uint32_t>(code)};
  semihost(kSysExitExtended, block);
  for (;;) {
  }
}

void print(const char* text) { semihost(kSysWrite0, text); }

void print_uint(uint64_t v) {
  char digits[21];
  size_t i = sizeof digits - 1;
  digits[i] = '\0';
  for (size_t k = 0; k < 20; ++k) {
    digits[--i] = static_cast<char>('0' + v % 10);
    v /= 10;
    if (v == 0) break;
  }
  print(digits + i);
}

void uart_init() {
  uart().bauddiv = kSysClockHz / kBaud;
  uart().ctrl = 0x3;  // TX and RX enabled, no interrupts
  // QEMU's CMSDK UART holds back the first received byte (about a second)
  // unless the data register is read once after RX is enabled.
  (void)uart().data;
}

bool uart_read(uint8_t* byte) {
  if ((uart().state & kRxFull) == 0) return false;
  *byte = static_cast<uint8_t>(uart().data);
  return true;
}

void uart_write(const uint8_t* data, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    while ((uart().state & kTxFull) != 0) {
    }
    uart().data = data[i];
  }
}

void counter_start() {
  systick().csr = 0;
  systick().rvr = kReload;
  systick().cvr = 0;
  g_wraps = 0;
  systick().csr = 0x7;
  // The cleared counter reads 0 until its first reload: start from there.
  for (uint32_t i = 0; i < 1000 && systick().cvr == 0; ++i) {
  }
  g_wraps = 0;
}

uint64_t counter_now() {
  uint32_t wraps = 0;
  uint32_t value = 0;
  // Re-read when the wrap interrupt came in between (at most once per 2^24 clocks).
  for (int i = 0; i < 4; ++i) {
    wraps = g_wraps;
    value = systick().cvr;
    if (wraps == g_wraps) break;
  }
  return (uint64_t{wraps} << 24) + (kReload - value);
}

uint64_t uptime_ms() { return counter_now() / (kSysClockHz / 1000); }

void stack_repaint() {
  uint32_t* sp = nullptr;
  __asm__ volatile("mov %0, sp" : "=r"(sp));
  uint32_t* end = sp - kRepaintMarginWords;
  for (uint32_t* p = __stack_bottom; p < end; ++p) *p = kPaint;
}

size_t stack_high_water() {
  const uint32_t* p = __stack_bottom;
  while (p < __stack_top && *p == kPaint) ++p;
  return static_cast<size_t>(__stack_top - p) * sizeof(uint32_t);
}

size_t stack_depth() {
  uint32_t* sp = nullptr;
  __asm__ volatile("mov %0, sp" : "=r"(sp));
  return static_cast<size_t>(__stack_top - sp) * sizeof(uint32_t);
}


}  // namespace fh::mps2

extern "C" void SysTick_Handler() { fh::mps2::g_wraps = fh::mps2::g_wraps + 1; }
