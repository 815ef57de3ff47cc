#include "platform/mps2/semihost_flash.hpp"

#include "platform/mps2/board.hpp"

namespace fh::mps2 {
namespace {

constexpr size_t kBlock = 256;  // bytes per semihosting call
constexpr int kPowerCutExit = 3;

}  // namespace

SemihostFlash::SemihostFlash(const char* path, size_t bytes, size_t sector)
    : bytes_(bytes), sector_(sector) {
  handle_ = sh_open(path, kUpdateBinary);
  if (handle_ < 0) handle_ = sh_open(path, kCreateUpdateBinary);
  if (handle_ < 0) return;
  // Erased bytes from the image's end to the flash's: all of it when new, the
  // event log's sectors for an image from before them.
  const long have = sh_length(handle_);
  if (have >= 0 && static_cast<size_t>(have) < bytes_) {
    uint8_t erased[kBlock];
    for (uint8_t& b : erased) b = 0xFF;
    if (!sh_seek(handle_, static_cast<size_t>(have))) {
      handle_ = -1;
      return;
    }
    for (size_t at = static_cast<size_t>(have); at < bytes_; at += kBlock) {
      const size_t n = bytes_ - at < kBlock ? bytes_ - at : kBlock;
      if (!sh_write(handle_, erased, n)) {
        handle_ = -1;
        return;
      }
    }
  }
  if (sh_length(handle_) != static_cast<long>(bytes_)) {
    sh_close(handle_);  // not an image of this flash
    handle_ = -1;
  }
}

void SemihostFlash::cut_now() { sh_exit(kPowerCutExit); }

bool SemihostFlash::read(size_t addr, uint8_t* out, size_t n) const {
  if (handle_ < 0 || addr > bytes_ || n > bytes_ - addr) return false;
  return n == 0 || (sh_seek(handle_, addr) && sh_read(handle_, out, n));
}

bool SemihostFlash::write_at(size_t addr, const uint8_t* data, size_t n) {
  return n == 0 || (sh_seek(handle_, addr) && sh_write(handle_, data, n));
}

bool SemihostFlash::program(size_t addr, const uint8_t* data, size_t n) {
  if (handle_ < 0 || addr > bytes_ || n > bytes_ - addr) return false;
  uint8_t cells[kBlock];
  for (size_t at = 0; at < n; at += kBlock) {
    const size_t want = n - at < kBlock ? n - at : kBlock;
    const size_t k = allowed(want);
    if (!read(addr + at, cells, k)) return false;
    for (size_t i = 0; i < k; ++i) cells[i] = static_cast<uint8_t>(cells[i] & data[at + i]);
    if (!write_at(addr + at, cells, k)) return false;
    spend(k);
    if (k < want) cut_now();
  }
  return true;
}

bool SemihostFlash::erase_sector(size_t addr) {
  if (handle_ < 0 || addr % sector_ != 0 || addr >= bytes_) return false;
  uint8_t erased[kBlock];
  for (uint8_t& b : erased) b = 0xFF;
  for (size_t at = 0; at < sector_; at += kBlock) {
    const size_t want = sector_ - at < kBlock ? sector_ - at : kBlock;
    const size_t k = allowed(want);
    if (!write_at(addr + at, erased, k)) return false;
    spend(k);
    if (k < want) cut_now();
  }
  return true;
}

}  // namespace fh::mps2
