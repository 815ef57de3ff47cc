// fiberhand-fw-sim: the x86 firmware as a device process, serving the device
// link on TCP so the host's real `fiberhand device` commands talk to it over
// a real byte stream.
//
//   fiberhand-fw-sim --listen HOST:PORT --flash FILE [--glove-id ID] [--left]
//                    [--secret-file FILE] [--power-cut-after N]
//   fiberhand-fw-sim --version | --help
//
// --secret-file FILE: the device's unlock secret (64 hex digits), as the
// factory provisions it; without it the factory calibration cannot be
// replaced (firmware/device/README.md, "Factory unlock").
// --power-cut-after N: the process ends (exit code 3) after N more byte
// operations on the flash, as a power cut would (tests of the store).
//
// PORT 0 picks a free port; the process prints "listening on HOST:PORT" once
// it accepts connections (one client at a time). FILE is the device's flash
// (created erased when missing): the two calibration slots, then the event
// log's sectors, so a calibration written and the log survive a restart and
// a process killed mid-write leaves what a power cut would. An image from
// before the log (48 KiB) is extended with erased sectors.
// The link itself (frames, commands, streamed frames, NAKs) is
// device/link_server.hpp, shared with the MPS2 board's UART main.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/random.h>
#include <sys/socket.h>
#include <unistd.h>

#include <time.h>

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "common/build_info.hpp"
#include "device/device.hpp"
#include "device/link_server.hpp"
#include "platform/x86/file_flash.hpp"

namespace {

constexpr size_t kSector = 4096;
constexpr size_t kSlot = 6 * kSector;  // 24 KiB per calibration slot
constexpr size_t kLogSectors = 4;      // the event log: at least 255 events
constexpr size_t kFlashBytes = 2 * kSlot + kLogSectors * kSector;  // 64 KiB

constexpr const char* kUsage =
    "usage: fiberhand-fw-sim --listen HOST:PORT --flash FILE [--glove-id ID] [--left] "
    "[--secret-file FILE] [--power-cut-after N]\n"
    "       fiberhand-fw-sim --version\n";

timespec g_start;

uint64_t uptime_ms() {
  timespec now{};
  clock_gettime(CLOCK_MONOTONIC, &now);
  const int64_t ms = (now.tv_sec - g_start.tv_sec) * 1000 + (now.tv_nsec - g_start.tv_nsec) / 1000000;
  return ms > 0 ? static_cast<uint64_t>(ms) : 0;
}

int usage() {
  std::fputs(kUsage, stderr);
  return 2;
}

// A whole decimal integer in [lo, hi]: no sign games, no trailing text, no overflow.
bool parse_int(const char* text, long long lo, long long hi, long long* out) {
  if (*text == '\0') return false;
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(text, &end, 10);
  if (errno != 0 || *end != '\0' || v < lo || v > hi) return false;
  *out = v;
  return true;
}

bool send_all(int fd, const uint8_t* data, size_t n) {
  while (n > 0) {
    const ssize_t k = send(fd, data, n, MSG_NOSIGNAL);
    if (k <= 0) return false;
    data += k;
    n -= static_cast<size_t>(k);
  }
  return true;
}

void fill_random(uint8_t* out, size_t n) {
  while (n > 0) {
    const ssize_t k = getrandom(out, n, 0);
    if (k <= 0) std::abort();  // no entropy: never hand out a guessable challenge
    out += k;
    n -= static_cast<size_t>(k);
  }
}

// 64 hex digits (surrounding whitespace allowed).
bool read_secret(const char* path, uint8_t (&secret)[fh::kUnlockSecretBytes]) {
  std::FILE* f = std::fopen(path, "r");
  if (f == nullptr) return false;
  char text[160] = {};
  const size_t n = std::fread(text, 1, sizeof text - 1, f);
  std::fclose(f);
  return fh::parse_secret_hex(text, n, secret);
}

}  // namespace

int main(int argc, char** argv) {
  const char* listen_at = nullptr;
  const char* flash_path = nullptr;
  clock_gettime(CLOCK_MONOTONIC, &g_start);
  fh::DeviceIdentity id{"FH-MCU x86 sim", fh::kFirmwareVersion, fh::kBuildId, {}, false,
                        nullptr, fill_random, uptime_ms};
  static uint8_t secret[fh::kUnlockSecretBytes];
  const char* glove = "FH-L1-0001";
  long long cut_after = -1;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--listen") == 0 && i + 1 < argc) {
      listen_at = argv[++i];
    } else if (std::strcmp(argv[i], "--flash") == 0 && i + 1 < argc) {
      flash_path = argv[++i];
    } else if (std::strcmp(argv[i], "--glove-id") == 0 && i + 1 < argc) {
      glove = argv[++i];
    } else if (std::strcmp(argv[i], "--secret-file") == 0 && i + 1 < argc) {
      if (!read_secret(argv[++i], secret)) {
        std::fprintf(stderr, "fiberhand-fw-sim: %s does not hold a 64-hex-digit secret\n", argv[i]);
        return 2;
      }
      id.unlock_secret = secret;
    } else if (std::strcmp(argv[i], "--left") == 0) {
      id.left = true;
    } else if (std::strcmp(argv[i], "--power-cut-after") == 0 && i + 1 < argc) {
      if (!parse_int(argv[++i], 0, INT64_MAX, &cut_after)) {
        std::fprintf(stderr, "fiberhand-fw-sim: --power-cut-after: expected a byte count >= 0, "
                     "got '%s'\n", argv[i]);
        return 2;
      }
    } else if (std::strcmp(argv[i], "--help") == 0 || std::strcmp(argv[i], "-h") == 0) {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (std::strcmp(argv[i], "--version") == 0) {
      std::printf("fiberhand-fw-sim %s (%s)\n", fh::kFirmwareVersion, fh::kBuildId);
      return 0;
    } else {
      return usage();
    }
  }
  if (listen_at == nullptr || flash_path == nullptr) return usage();
  const size_t glove_len = std::strlen(glove);
  if (glove_len == 0 || glove_len > fh::kGloveIdBytes) {
    std::fprintf(stderr, "fiberhand-fw-sim: glove id must be 1..16 bytes\n");
    return 2;
  }
  std::memcpy(id.glove_id, glove, glove_len);
  char host[64] = {};
  const char* colon = std::strrchr(listen_at, ':');
  if (colon == nullptr || static_cast<size_t>(colon - listen_at) >= sizeof host) return usage();
  std::memcpy(host, listen_at, static_cast<size_t>(colon - listen_at));
  long long port = 0;
  if (!parse_int(colon + 1, 0, 65535, &port)) {
    std::fprintf(stderr, "fiberhand-fw-sim: --listen %s: the port must be 0..65535 (0: any free "
                 "one)\n", listen_at);
    return 2;
  }

  static fh::FileFlash flash(flash_path, kFlashBytes, kSector);
  if (!flash.ok()) {
    std::fprintf(stderr, "fiberhand-fw-sim: cannot use %s as a %zu-byte flash image\n", flash_path,
                 kFlashBytes);
    return 2;
  }
  static fh::Device device(&flash, kSlot, id);
  const fh::StoreStatus boot = device.boot();
  if (cut_after >= 0) flash.die_after(static_cast<size_t>(cut_after));
  std::fprintf(stderr, "fiberhand-fw-sim: calibration %s\n",
               boot == fh::StoreStatus::kOk ? "loaded" : fh::to_string(boot));
  // Static: the device with its buffers and pipeline is ~100 KB, as on the MCU.
  static fh::LinkServer link(&device);

  const int server = socket(AF_INET, SOCK_STREAM, 0);
  const int one = 1;
  setsockopt(server, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  if (inet_pton(AF_INET, host, &addr.sin_addr) != 1 ||
      bind(server, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || listen(server, 1) != 0) {
    std::fprintf(stderr, "fiberhand-fw-sim: cannot listen on %s\n", listen_at);
    return 2;
  }
  socklen_t len = sizeof addr;
  getsockname(server, reinterpret_cast<sockaddr*>(&addr), &len);
  std::printf("listening on %s:%d\n", host, ntohs(addr.sin_port));
  std::fflush(stdout);
  for (;;) {
    const int client = accept(server, nullptr, nullptr);
    if (client < 0) continue;
    setsockopt(client, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    uint8_t buf[4096];
    for (;;) {
      const ssize_t n = recv(client, buf, sizeof buf, 0);
      if (n <= 0) break;
      bool ok = true;
      for (ssize_t i = 0; i < n && ok; ++i) {
        const size_t w = link.push(buf[i]);
        if (w > 0) ok = send_all(client, link.wire(), w);
      }
      if (!ok) break;
    }
    close(client);
  }
}
