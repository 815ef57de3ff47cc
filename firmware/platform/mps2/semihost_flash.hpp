// The emulated board's calibration flash: NOR semantics (erase to 0xFF by
// sector, program clears bits) over a host file through semihosting, every
// operation written through at once, so the store survives a restart of QEMU
// and killing QEMU mid-write leaves exactly the bytes written so far, as a
// power cut would. Platform code, no heap.
#pragma once

#include <cstddef>
#include <cstdint>

#include "store/flash.hpp"

namespace fh::mps2 {

class SemihostFlash final : public Flash {
 public:
  // Opens path, creating an erased image of `bytes` when it does not exist
  // (a smaller, older image is extended with erased bytes); ok() is false
  // when it cannot be opened or is larger.
  SemihostFlash(const char* path, size_t bytes, size_t sector);
  SemihostFlash(const SemihostFlash&) = delete;
  SemihostFlash& operator=(const SemihostFlash&) = delete;
  ~SemihostFlash() = default;

  bool ok() const { return handle_ >= 0; }
  size_t size() const override { return bytes_; }
  size_t sector_size() const override { return sector_; }
  bool read(size_t addr, uint8_t* out, size_t n) const override;
  bool program(size_t addr, const uint8_t* data, size_t n) override;
  bool erase_sector(size_t addr) override;

  // Fault injection (as x86's FileFlash::die_after): after `bytes` more byte
  // operations QEMU exits at once with code 3; what was written stays.
  void die_after(size_t bytes) {
    budget_ = bytes;
    limited_ = true;
  }

 private:
  // Bytes of an n-byte operation to carry out; past the budget the write of
  // those bytes is followed by the end (cut_now).
  size_t allowed(size_t n) const { return !limited_ || n <= budget_ ? n : budget_; }
  void spend(size_t n) {
    if (limited_) budget_ -= n;
  }
  [[noreturn]] static void cut_now();
  bool write_at(size_t addr, const uint8_t* data, size_t n);

  int handle_ = -1;
  size_t bytes_;
  size_t sector_;
  size_t budget_ = 0;
  bool limited_ = false;
};

}  // namespace fh::mps2
