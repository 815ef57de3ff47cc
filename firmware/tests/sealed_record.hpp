// A calibration record as the host writes it: its other fields, then its own
// digest (device/calibration.hpp kRecordTrailerBytes; the host's
// fiberhand.device.calibration.seal, which the host tests hold to this one).
// golden/calibration.bin stays a record from before the digest, so the tests
// seal it here and also use it as the "old record".
#pragma once

#include <cstdint>
#include <vector>

#include "device/calibration.hpp"

namespace fh::test {

inline std::vector<uint8_t> sealed(std::vector<uint8_t> body) {
  uint8_t t[kRecordTrailerBytes];
  make_record_trailer(body.data(), body.size(), t);
  body.insert(body.end(), t, t + sizeof t);
  return body;
}

}  // namespace fh::test
