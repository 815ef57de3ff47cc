#include "platform/x86/file_flash.hpp"

#include <cstdlib>

namespace fh {
namespace {

constexpr size_t kBlock = 4096;  // bytes moved per stdio call

bool seek(std::FILE* f, size_t addr) {
  return std::fseek(f, static_cast<long>(addr), SEEK_SET) == 0;
}

}  // namespace

FileFlash::FileFlash(const char* path, size_t bytes, size_t sector)
    : bytes_(bytes), sector_(sector) {
  file_ = std::fopen(path, "r+b");
  if (file_ == nullptr) file_ = std::fopen(path, "w+b");
  if (file_ == nullptr) return;
  // Erased bytes from the image's end to the flash's (all of it when new).
  long have = std::fseek(file_, 0, SEEK_END) == 0 ? std::ftell(file_) : -1;
  if (have >= 0 && static_cast<size_t>(have) < bytes_) {
    uint8_t erased[kBlock];
    for (uint8_t& b : erased) b = 0xFF;
    for (size_t at = static_cast<size_t>(have); at < bytes_; at += kBlock) {
      const size_t n = bytes_ - at < kBlock ? bytes_ - at : kBlock;
      if (std::fwrite(erased, 1, n, file_) != n) {
        have = -1;
        break;
      }
    }
    if (have >= 0 && std::fflush(file_) == 0) have = std::ftell(file_);
  }
  if (have != static_cast<long>(bytes_)) {
    std::fclose(file_);  // not an image of this flash
    file_ = nullptr;
  }
}

bool FileFlash::spend(size_t n) {
  if (!limited_) return true;
  if (n <= budget_) {
    budget_ -= n;
    return true;
  }
  return false;
}

FileFlash::~FileFlash() {
  if (file_ != nullptr) std::fclose(file_);
}

bool FileFlash::read(size_t addr, uint8_t* out, size_t n) const {
  if (file_ == nullptr || addr > bytes_ || n > bytes_ - addr) return false;
  return seek(file_, addr) && std::fread(out, 1, n, file_) == n;
}

bool FileFlash::program(size_t addr, const uint8_t* data, size_t n) {
  if (file_ == nullptr || addr > bytes_ || n > bytes_ - addr) return false;
  uint8_t cells[kBlock];
  for (size_t at = 0; at < n; at += kBlock) {
    size_t k = n - at < kBlock ? n - at : kBlock;
    const bool last = !spend(k);
    if (last) k = budget_;  // the bytes programmed before the supply drops
    if (!read(addr + at, cells, k)) return false;
    for (size_t i = 0; i < k; ++i) cells[i] = static_cast<uint8_t>(cells[i] & data[at + i]);
    if (!seek(file_, addr + at) || std::fwrite(cells, 1, k, file_) != k) return false;
    if (last) {
      std::fflush(file_);
      std::_Exit(3);
    }
  }
  return std::fflush(file_) == 0;  // a killed process keeps what was written
}

bool FileFlash::erase_sector(size_t addr) {
  if (file_ == nullptr || addr % sector_ != 0 || addr >= bytes_) return false;
  uint8_t erased[kBlock];
  for (uint8_t& b : erased) b = 0xFF;
  for (size_t at = 0; at < sector_; at += kBlock) {
    size_t k = sector_ - at < kBlock ? sector_ - at : kBlock;
    const bool last = !spend(k);
    if (last) k = budget_;
    if (!seek(file_, addr + at) || std::fwrite(erased, 1, k, file_) != k) return false;
    if (last) {
      std::fflush(file_);
      std::_Exit(3);
    }
  }
  return std::fflush(file_) == 0;
}

}  // namespace fh
