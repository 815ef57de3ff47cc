// The flash the calibration store lives in, as NOR flash behaves: erased
// bytes read 0xFF, erasing works on whole sectors, and programming can only
// clear bits (the cell becomes old AND new). The x86 device backs it with a
// file; tests use RamFlash with fault injection: a power cut after a budget
// of byte operations (every later byte is lost and the call fails, as when
// the supply drops mid-write; a sector erase proceeds byte by byte), and
// bit flips.
#pragma once

#include <cstddef>
#include <cstdint>

namespace fh {

class Flash {
 public:
  virtual size_t size() const = 0;
  virtual size_t sector_size() const = 0;
  [[nodiscard]] virtual bool read(size_t addr, uint8_t* out, size_t n) const = 0;
  [[nodiscard]] virtual bool program(size_t addr, const uint8_t* data, size_t n) = 0;
  [[nodiscard]] virtual bool erase_sector(size_t addr) = 0;

 protected:
  Flash() = default;
  Flash(const Flash&) = default;
  Flash& operator=(const Flash&) = default;
  ~Flash() = default;
};

template <size_t kBytes, size_t kSector>
class RamFlash final : public Flash {
  static_assert(kBytes % kSector == 0, "whole sectors");

 public:
  RamFlash() {
    for (uint8_t& b : cells_) b = 0xFF;
  }
  size_t size() const override { return kBytes; }
  size_t sector_size() const override { return kSector; }

  bool read(size_t addr, uint8_t* out, size_t n) const override {
    if (addr > kBytes || n > kBytes - addr) return false;
    for (size_t i = 0; i < kBytes; ++i) {
      if (i >= n) break;
      out[i] = cells_[addr + i];
    }
    return true;
  }

  bool program(size_t addr, const uint8_t* data, size_t n) override {
    if (addr > kBytes || n > kBytes - addr) return false;
    for (size_t i = 0; i < kBytes; ++i) {
      if (i >= n) break;
      if (!spend()) return false;
      cells_[addr + i] = static_cast<uint8_t>(cells_[addr + i] & data[i]);
    }
    return true;
  }

  bool erase_sector(size_t addr) override {
    if (addr % kSector != 0 || addr >= kBytes) return false;
    for (size_t i = 0; i < kSector; ++i) {
      if (!spend()) return false;
      cells_[addr + i] = 0xFF;
    }
    return true;
  }

  // Fault injection: power fails after `bytes` more byte operations; restore_power ends it.
  void cut_power_after(size_t bytes) {
    budget_ = bytes;
    limited_ = true;
  }
  void restore_power() { limited_ = false; }
  bool powered() const { return !limited_ || budget_ > 0; }
  size_t operations() const { return operations_; }  // byte operations done so far
  void flip_bit(size_t addr, int bit) { cells_[addr] = static_cast<uint8_t>(cells_[addr] ^ (1U << bit)); }

 private:
  bool spend() {
    if (limited_) {
      if (budget_ == 0) return false;
      --budget_;
    }
    ++operations_;
    return true;
  }

  uint8_t cells_[kBytes];
  size_t budget_ = 0;
  bool limited_ = false;
  size_t operations_ = 0;
};

}  // namespace fh
