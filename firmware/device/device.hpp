// The device's command handler, free of I/O: one Command (a link frame's
// payload, proto/fiberhand/v1/device.proto) in, one encoded Reply out. It
// owns the calibration store, a RAM copy of the active calibration record
// (which the tunnel tables point into) and the pipeline built from it.
// Calibration writes are staged in RAM chunk by chunk, checked whole (size,
// CRC, parse_calibration with this device's glove id) and only then written
// to the store (inactive slot, read-back, commit marker last), so a bad or
// interrupted write never replaces the active calibration.
#pragma once

#include <cstddef>
#include <cstdint>

#include "device/calibration.hpp"
#include "fiberhand/v1/device.pb.h"
#include "link/frame.hpp"
#include "pipeline/pipeline.hpp"
#include "store/store.hpp"

namespace fh {

constexpr size_t kMaxRecordBytes = 24 * 1024;
constexpr size_t kMaxChunkBytes = 1024;

struct DeviceIdentity {
  const char* hardware_version;
  const char* firmware_version;
  const char* build_id;
  uint8_t glove_id[kGloveIdBytes];
  bool left;
};

struct DeviceStats {
  uint32_t commands = 0;
  uint32_t commands_refused = 0;
};

class Device {
 public:
  Device(Flash* flash, size_t slot_bytes, const DeviceIdentity& identity);
  ~Device();
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;

  // Mount the store and load its active calibration (kOk, kEmpty, or the
  // record's problem as kVerifyFailed when it no longer parses).
  StoreStatus boot();
  // Handle one command; returns the encoded Reply's size (0: out below kLinkMaxPayload).
  size_t handle(const uint8_t* command, size_t n, uint8_t* out, size_t cap);
  // The transport's link counters, reported in DeviceCounters (may be null).
  void set_link_counters(const LinkCounters* link) { link_ = link; }

  bool calibrated() const { return pipeline_ != nullptr; }
  const DeviceStats& stats() const { return stats_; }

 private:
  bool load_active();
  void drop_pipeline();

  CalibrationStore store_;
  DeviceIdentity identity_;
  const LinkCounters* link_ = nullptr;
  uint8_t active_[kMaxRecordBytes];
  size_t active_n_ = 0;
  uint8_t staging_[kMaxRecordBytes];
  size_t staging_total_ = 0;
  size_t staging_received_ = 0;
  uint32_t staging_crc_ = 0;
  bool staging_open_ = false;
  Calibration calibration_;
  IkModel model_;
  alignas(Pipeline) unsigned char pipeline_storage_[sizeof(Pipeline)];
  Pipeline* pipeline_ = nullptr;
  DeviceStats stats_;
  // Message buffers (2.8 KB and 1.2 KB): members, not stack.
  fiberhand_v1_Command command_;
  fiberhand_v1_Reply reply_;
  WavelengthFrame frame_;
  PoseFrame pose_;
};

}  // namespace fh
