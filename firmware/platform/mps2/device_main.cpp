// fiberhand-mps2: the firmware as a device on QEMU's mps2-an386, serving the
// device link (device/link_server.hpp, the same loop as x86's
// fiberhand-fw-sim) on the CMSDK UART0, which QEMU puts on a TCP socket:
//
//   qemu-system-arm -M mps2-an386 -kernel fiberhand-mps2.elf -display none
//     -serial tcp:127.0.0.1:PORT,server=on,wait=off
//     -semihosting-config enable=on,target=native,arg=fiberhand-mps2,arg=--flash,arg=FILE[,...]
//
// Arguments (semihosting): --flash FILE [--glove-id ID] [--left]
// [--secret-file FILE] [--entropy FILE] [--power-cut-after N], or --version.
// FILE is the device's flash, the calibration slots and the event log's
// sectors (semihost_flash.hpp: created erased, written through; an image from
// before the log is extended). --secret-file: the unlock secret as 64 hex digits, standing in for
// the OTP or read-protected sector it is provisioned into on a real part.
// --entropy (default /dev/urandom of the host): the challenges' random bytes,
// standing in for the MCU's TRNG (nRF5340's RNG, STM32U5's RNG). Exit codes:
// 2 bad arguments, 3 the --power-cut-after budget ran out, 4 a fault.
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "common/build_info.hpp"
#include "device/device.hpp"
#include "device/link_server.hpp"
#include "platform/mps2/board.hpp"
#include "platform/mps2/semihost_flash.hpp"

namespace {

constexpr size_t kSector = 4096;
constexpr size_t kSlot = 6 * kSector;  // 24 KiB per calibration slot, as on x86
constexpr size_t kLogSectors = 4;      // the event log, as on x86
constexpr size_t kFlashBytes = 2 * kSlot + kLogSectors * kSector;  // 64 KiB
constexpr int kMaxArgs = 16;

int g_entropy = -1;

void fill_random(uint8_t* out, size_t n) {
  // No entropy: never hand out a guessable challenge.
  if (g_entropy < 0 || !fh::mps2::sh_read(g_entropy, out, n)) __builtin_trap();
}

// 64 hex digits (surrounding whitespace allowed), as fiberhand-fw-sim reads it.
bool read_secret(const char* path, uint8_t (&secret)[fh::kUnlockSecretBytes]) {
  const int h = fh::mps2::sh_open(path, fh::mps2::kReadBinary);
  if (h < 0) return false;
  char text[160] = {};
  const size_t n = fh::mps2::sh_read_some(h, text, sizeof text - 1);
  fh::mps2::sh_close(h);
  return fh::parse_secret_hex(text, n, secret);
}

bool parse_count(const char* s, size_t* out) {
  size_t v = 0;
  size_t i = 0;
  for (; s[i] != '\0' && i < 10; ++i) {
    if (s[i] < '0' || s[i] > '9') return false;
    v = v * 10 + static_cast<size_t>(s[i] - '0');
  }
  *out = v;
  return i > 0 && s[i] == '\0';
}

int usage() {
  fh::mps2::print(
      "usage: fiberhand-mps2 --flash FILE [--glove-id ID] [--left] [--secret-file FILE] "
      "[--entropy FILE] [--power-cut-after N] | --version\n");
  return 2;
}

char g_args[512];
uint8_t g_secret[fh::kUnlockSecretBytes];

}  // namespace

int fh::mps2::app_main() {
  const char* argv[kMaxArgs] = {};
  const int argc = fh::mps2::sh_arguments(g_args, sizeof g_args, argv, kMaxArgs);
  fh::DeviceIdentity id{"FH-MCU mps2-an386 QEMU", fh::kFirmwareVersion, fh::kBuildId, {}, false,
                        nullptr, fill_random, fh::mps2::uptime_ms};
  const char* flash_path = nullptr;
  const char* glove = "FH-L1-0001";
  const char* entropy = "/dev/urandom";
  size_t cut_after = 0;
  bool cut = false;
  for (int i = 1; i < argc; ++i) {
    const bool has_value = i + 1 < argc;
    if (std::strcmp(argv[i], "--flash") == 0 && has_value) {
      flash_path = argv[++i];
    } else if (std::strcmp(argv[i], "--glove-id") == 0 && has_value) {
      glove = argv[++i];
    } else if (std::strcmp(argv[i], "--secret-file") == 0 && has_value) {
      if (!read_secret(argv[++i], g_secret)) {
        fh::mps2::print("fiberhand-mps2: the secret file does not hold a 64-hex-digit secret\n");
        return 2;
      }
      id.unlock_secret = g_secret;
    } else if (std::strcmp(argv[i], "--entropy") == 0 && has_value) {
      entropy = argv[++i];
    } else if (std::strcmp(argv[i], "--left") == 0) {
      id.left = true;
    } else if (std::strcmp(argv[i], "--power-cut-after") == 0 && has_value) {
      if (!parse_count(argv[++i], &cut_after)) return usage();
      cut = true;
    } else if (std::strcmp(argv[i], "--version") == 0) {
      fh::mps2::print("fiberhand-mps2 ");
      fh::mps2::print(fh::kFirmwareVersion);
      fh::mps2::print(" (");
      fh::mps2::print(fh::kBuildId);
      fh::mps2::print(")\n");
      return 0;
    } else {
      return usage();
    }
  }
  if (flash_path == nullptr) return usage();
  size_t glove_len = 0;
  for (; glove[glove_len] != '\0' && glove_len <= fh::kGloveIdBytes; ++glove_len) {
    if (glove_len < fh::kGloveIdBytes) id.glove_id[glove_len] = static_cast<uint8_t>(glove[glove_len]);
  }
  if (glove_len == 0 || glove_len > fh::kGloveIdBytes) {
    fh::mps2::print("fiberhand-mps2: glove id must be 1..16 bytes\n");
    return 2;
  }
  g_entropy = fh::mps2::sh_open(entropy, fh::mps2::kReadBinary);
  if (g_entropy < 0) {
    fh::mps2::print("fiberhand-mps2: cannot open the entropy source\n");
    return 2;
  }
  static fh::mps2::SemihostFlash flash(flash_path, kFlashBytes, kSector);
  if (!flash.ok()) {
    fh::mps2::print("fiberhand-mps2: cannot use the flash file as a 64 KiB flash image\n");
    return 2;
  }
  fh::mps2::counter_start();  // the uptime of events and counters
  static fh::Device device(&flash, kSlot, id);
  const fh::StoreStatus boot = device.boot();
  if (cut) flash.die_after(cut_after);
  static fh::LinkServer link(&device);
  fh::mps2::uart_init();
  fh::mps2::print("fiberhand-mps2: calibration ");
  fh::mps2::print(boot == fh::StoreStatus::kOk ? "loaded" : fh::to_string(boot));
  fh::mps2::print("; serving the link on UART0\n");
  for (;;) {
    uint8_t byte = 0;
    if (!fh::mps2::uart_read(&byte)) continue;
    const size_t w = link.push(byte);
    if (w > 0) fh::mps2::uart_write(link.wire(), w);
  }
}
