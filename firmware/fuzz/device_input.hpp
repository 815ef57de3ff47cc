// fuzz_device_command's input layout, shared by the target and the seed
// generator: byte 0 says how the device starts (bit 0: its flash holds the
// golden calibration record, else it is empty), then commands, each a u16
// little-endian length and that many bytes of a Command; a last command
// shorter than its length takes what is left.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "device/device.hpp"
#include "tests/golden_io.hpp"
#include "tests/sealed_record.hpp"
#include "tests/test_identity.hpp"

namespace fh::fuzz {

constexpr uint8_t kStartCalibrated = 0x01;
constexpr size_t kMaxCommands = 64;

// A provisioned device whose challenges are always the same bytes, so a seed
// can carry the right unlock answer (fuzzing, not security).
constexpr uint8_t kFuzzSecret[kUnlockSecretBytes] = {'f', 'u', 'z', 'z'};

inline void fuzz_random(uint8_t* out, size_t n) {
  for (size_t i = 0; i < n; ++i) out[i] = static_cast<uint8_t>(i * 7 + 1);
}

// The glove of the checked-in goldens.
inline DeviceIdentity fuzz_identity() {
  return test::golden_glove_identity("FH-MCU rev A", "fuzz", kFuzzSecret, fuzz_random);
}

// golden/calibration.bin ("FHGC", version, count, u32 size, the record),
// sealed with its digest as the host writes records (the golden predates it).
inline std::vector<uint8_t> golden_calibration_record(const std::string& golden_dir) {
  const std::vector<uint8_t> blob = test::read_file(golden_dir + "/calibration.bin");
  if (blob.size() < 12) return {};
  const uint8_t* p = blob.data() + 8;
  const uint32_t n = test::get<uint32_t>(p);
  if (n > blob.size() - 12) return {};
  return test::sealed(std::vector<uint8_t>(p, p + n));
}

inline void append_command(std::vector<uint8_t>* input, const std::vector<uint8_t>& command) {
  input->push_back(static_cast<uint8_t>(command.size() & 0xFFU));
  input->push_back(static_cast<uint8_t>(command.size() >> 8));
  input->insert(input->end(), command.begin(), command.end());
}

}  // namespace fh::fuzz
