// The device's command handler, free of I/O: one Command (a link frame's
// payload, proto/fiberhand/v1/device.proto) in, one encoded Reply out. It
// owns the calibration store, a RAM copy of the active calibration record
// (which the tunnel tables point into) and the pipeline built from it.
// Calibration writes are staged in RAM chunk by chunk, checked whole (size,
// CRC, the record's own digest, parse_calibration with this device's glove
// id, and the factory lock)
// and only then written to the store (inactive slot, read-back, commit marker
// last), so a bad or interrupted write never replaces the active calibration.
// A repeated command (same id, same bytes: a host's retry) is answered from
// the reply cache and not executed twice.
//
// The flash holds the store's two slots at 0 and slot_bytes and, in the whole
// sectors after them, the event log (store/event_log.hpp): boot, calibration
// writes and refusals, unlocks and resets, read with GetLog. A flash with
// fewer than two sectors after the slots keeps no log (GetLog says capacity 0).
// Link errors are not logged: a noisy link makes hundreds a second, which
// would flush the ring and wear the flash; DeviceCounters counts them.
//
// Counters are since boot: the pipeline's are carried over when a commit
// replaces the pipeline.
#pragma once

#include <cstddef>
#include <cstdint>

#include "device/calibration.hpp"
#include "device/unlock.hpp"
#include "fiberhand/v1/device.pb.h"
#include "link/frame.hpp"
#include "pipeline/pipeline.hpp"
#include "store/event_log.hpp"
#include "store/store.hpp"

namespace fh {

constexpr size_t kMaxRecordBytes = 24 * 1024;
constexpr size_t kMaxChunkBytes = 1024;

// Link frame types (firmware/link/frame.hpp's type byte).
constexpr uint8_t kFrameCommand = 1;
constexpr uint8_t kFrameReply = 2;
constexpr uint8_t kFramePose = 3;        // streamed PoseFrame
constexpr uint8_t kFrameWavelengths = 4; // streamed DeviceWavelengthFrame
constexpr uint8_t kFrameNak = 5;         // empty: the device dropped a damaged frame

constexpr size_t kLogPage = 8;  // events per GetLog reply (device.options EventLog.events)

// Milliseconds since boot (the platform's monotonic clock).
using UptimeFn = uint64_t (*)();

struct DeviceIdentity {
  const char* hardware_version;
  const char* firmware_version;  // common/build_info.hpp's on the devices
  const char* build_id;
  uint8_t glove_id[kGloveIdBytes];
  bool left;
  const uint8_t* unlock_secret;  // kUnlockSecretBytes, or null: never unlockable
  RandomFn random;               // the challenge's entropy
  UptimeFn uptime_ms;            // the events' and counters' clock; null: always 0
};

struct DeviceStats {
  uint32_t commands = 0;
  uint32_t commands_refused = 0;
  uint32_t commands_repeated = 0;
  uint32_t frames_streamed = 0;
  uint32_t stream_frames_refused = 0;
  uint32_t log_write_failures = 0;
};

// What the store's active record is to this firmware (proto CalibrationState).
enum class CalibrationState : uint8_t { kEmpty = 1, kLoaded = 2, kUnusable = 3 };

// The event log's kinds (proto EventKind), and what a LogRecord's fields hold
// for each: code = the CalibrationState (boot) or the ErrorCode (refusals,
// unlock failures); reason + status = why (an EventReason and the status of
// the enum it names); a = the store's sequence (boot, written) or the unlock
// failures so far; b = the record's size; digest = the first 16 bytes of the
// record's SHA-256 (boot and written when there is a record; a refused commit's
// staged record).
enum class EventKind : uint8_t {
  kBoot = 1,
  kCalibrationWritten = 2,
  kCalibrationRefused = 3,
  kUnlocked = 4,
  kUnlockFailed = 5,
  kReset = 6,
};

// Why something was refused: which status enum a record's status byte is.
// One table of words for a reply's message and an event's (device.cpp).
enum class EventReason : uint8_t {
  kNone,
  kSize,         // a write's announced size
  kChunk,        // a chunk out of order or past the size
  kEarlyCommit,  // a commit before the last chunk
  kCrc,          // the whole record's CRC against the announced one
  kCalibration,  // CalibrationStatus
  kTable,        // TableStatus
  kLocked,       // the factory part changed without the unlock
  kStore,        // StoreStatus
  kUnlock,       // UnlockStatus
  kFactoryChanged,  // (written) the factory part changed, with the unlock
};

// The wire frame (shifts from the unstrained wavelengths, valid bits) as the
// pipeline takes it; false when a field is out of range (nothing is used).
bool decode_wavelengths(const fiberhand_v1_DeviceWavelengthFrame& in, WavelengthFrame* out);

class Device {
 public:
  Device(Flash* flash, size_t slot_bytes, const DeviceIdentity& identity);
  ~Device();
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;

  // Mount the store and load its active calibration (kOk, kEmpty, or the
  // record's problem as kVerifyFailed when it no longer parses).
  StoreStatus boot();
  // Handle one command (id 0 is refused as reserved, so every reply has a
  // field set); returns the encoded Reply's size, 0 only when cap is below
  // kLinkMaxPayload.
  size_t handle(const uint8_t* command, size_t n, uint8_t* out, size_t cap);
  // A streamed DeviceWavelengthFrame (link frame type 4): its encoded
  // PoseFrame for a type-3 frame, or 0 when not streaming, not calibrated or
  // malformed (counted in stats()).
  size_t stream_frame(const uint8_t* message, size_t n, uint8_t* out, size_t cap);
  // The transport's link counters, reported in DeviceCounters (may be null).
  void set_link_counters(const LinkCounters* link) { link_ = link; }

  bool calibrated() const { return pipeline_ != nullptr; }
  bool streaming() const { return streaming_; }
  const DeviceStats& stats() const { return stats_; }
  CalibrationState calibration_state() const { return calibration_state_; }
  const EventLog& log() const { return log_; }

 private:
  bool load_active();
  void drop_pipeline();
  void execute(const fiberhand_v1_Command& c, fiberhand_v1_Reply* r);
  void info(fiberhand_v1_Reply* r) const;
  void counters(fiberhand_v1_Reply* r) const;
  void read_calibration(const fiberhand_v1_ReadCalibration& rc, fiberhand_v1_Reply* r) const;
  void write_calibration(const fiberhand_v1_WriteCalibration& w, fiberhand_v1_Reply* r);
  void commit(fiberhand_v1_Reply* r);
  void event_log(const fiberhand_v1_GetLog& g, fiberhand_v1_Reply* r);
  void render(const LogRecord& e, fiberhand_v1_DeviceEvent* out) const;
  void solve(fiberhand_v1_PoseFrame* p);  // frame_ -> pose_ -> p
  // A new record stamped with the uptime; log() appends it (a failure is counted).
  LogRecord event(EventKind kind) const;
  void log(LogRecord* e);
  // Refuse a calibration write: the reply's error and words, and its event
  // (with the staged record's digest when it was whole).
  void refuse_write(fiberhand_v1_Reply* r, fiberhand_v1_ErrorCode code, EventReason reason,
                    uint8_t status, uint32_t bytes, bool whole);

  CalibrationStore store_;
  EventLog log_;
  DeviceIdentity identity_;
  UnlockGate gate_;
  const LinkCounters* link_ = nullptr;
  uint8_t active_[kMaxRecordBytes];
  size_t active_n_ = 0;
  uint8_t staging_[kMaxRecordBytes];
  size_t staging_total_ = 0;
  size_t staging_received_ = 0;
  uint32_t staging_crc_ = 0;
  bool staging_open_ = false;
  bool staging_logged_ = false;  // this staged write's refusal is in the log already
  bool streaming_ = false;
  // The active record: how it stands, its SHA-256 (when it could be read) and,
  // when unusable, why.
  CalibrationState calibration_state_ = CalibrationState::kEmpty;
  uint8_t active_sha256_[kDigestBytes];
  bool active_sha256_valid_ = false;
  // What its own digest says (0: no record read; kMismatch: unusable for it).
  RecordIntegrity active_integrity_{};
  EventReason unusable_reason_ = EventReason::kNone;
  uint8_t unusable_status_ = 0;
  Calibration calibration_;
  Calibration check_;  // a staged record's parse
  IkModel model_;
  alignas(Pipeline) unsigned char pipeline_storage_[sizeof(Pipeline)];
  Pipeline* pipeline_ = nullptr;
  DeviceStats stats_;
  PipelineCounters retired_;  // counters of the pipelines before this one, since boot
  LogRecord page_[kLogPage];
  // The reply cache: the last command's id and CRC and its encoded reply.
  uint32_t last_id_ = 0;
  uint32_t last_crc_ = 0;
  bool has_last_ = false;
  uint8_t last_reply_[fiberhand_v1_Reply_size];
  size_t last_n_ = 0;
  // Message buffers (2.8 KB and 1.2 KB): members, not stack.
  fiberhand_v1_Command command_;
  fiberhand_v1_Reply reply_;
  WavelengthFrame frame_;
  PoseFrame pose_;
};

}  // namespace fh
