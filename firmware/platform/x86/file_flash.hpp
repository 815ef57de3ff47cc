// The x86 device's flash: a file of the flash's size, read and written in
// place with NOR semantics (erase to 0xFF by sector, program clears bits), so
// what the calibration store writes survives a restart of the process, and a
// process killed mid-write leaves exactly the bytes written so far. Platform
// code: stdio, used by the x86 device process and its tests only.
#pragma once

#include <cstddef>
#include <cstdio>

#include "store/flash.hpp"

namespace fh {

class FileFlash final : public Flash {
 public:
  // Opens path, creating an erased image of `bytes` when it does not exist;
  // a smaller image (an older layout with fewer sectors) is extended with
  // erased bytes. ok() is false when the file cannot be opened or is larger.
  FileFlash(const char* path, size_t bytes, size_t sector);
  ~FileFlash();
  FileFlash(const FileFlash&) = delete;
  FileFlash& operator=(const FileFlash&) = delete;

  bool ok() const { return file_ != nullptr; }
  size_t size() const override { return bytes_; }
  size_t sector_size() const override { return sector_; }
  bool read(size_t addr, uint8_t* out, size_t n) const override;
  bool program(size_t addr, const uint8_t* data, size_t n) override;
  bool erase_sector(size_t addr) override;

  // Fault injection for power-cut tests of the whole device: after `bytes`
  // more byte operations the process ends at once (std::_Exit, exit code 3),
  // as if the supply dropped; what was written until then stays in the file.
  void die_after(size_t bytes) {
    budget_ = bytes;
    limited_ = true;
  }

 private:
  bool spend(size_t n);  // false never returns: the process has ended
  size_t budget_ = 0;
  bool limited_ = false;
  std::FILE* file_ = nullptr;
  size_t bytes_;
  size_t sector_;
};

}  // namespace fh
