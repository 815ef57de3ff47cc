#include "device/device.hpp"

#include <new>

#include <pb_decode.h>
#include <pb_encode.h>

#include "common/crc32.hpp"
#include "device/unlock.hpp"
#include "generated/fiber_constants.hpp"

namespace fh {
namespace {

constexpr int kPeaks = kDigits * gen::kCores * gen::kGratings;
// The wire's bound on a shift, 1 um (2^28 pm x 2^8): far looser than the
// shape stage's plausibility (kMaxShiftQ8), it keeps nominal + shift in int32.
constexpr int32_t kMaxWireShiftQ8 = int32_t{1} << 28;

void copy_string(char* dst, size_t cap, const char* src) {
  size_t i = 0;
  for (; i + 1 < cap && src != nullptr && src[i] != '\0'; ++i) dst[i] = src[i];
  dst[i] = '\0';
}

// dst = a + b, cut to cap.
void join_string(char* dst, size_t cap, const char* a, const char* b) {
  copy_string(dst, cap, a);
  size_t n = 0;
  while (n + 1 < cap && dst[n] != '\0') ++n;
  copy_string(dst + n, cap - n, b);
}

void fail(fiberhand_v1_Reply* r, fiberhand_v1_ErrorCode code, const char* message) {
  r->error = code;
  copy_string(r->message, sizeof r->message, message);
  r->which_kind = 0;
}

// The words for a refusal, for the reply's message and the event's alike.
const char* reason_text(EventReason reason, uint8_t status) {
  switch (reason) {
    case EventReason::kNone: return "";
    case EventReason::kSize: return "calibration size out of range";
    case EventReason::kChunk: return "chunk out of order or past the announced size";
    case EventReason::kEarlyCommit: return "commit before the last chunk";
    case EventReason::kCrc: return "calibration CRC mismatch";
    case EventReason::kCalibration: return to_string(static_cast<CalibrationStatus>(status));
    case EventReason::kTable: return to_string(static_cast<TableStatus>(status));
    case EventReason::kLocked:
      return "factory calibration is write-protected: unlock with the station key";
    case EventReason::kStore: return to_string(static_cast<StoreStatus>(status));
    case EventReason::kUnlock: return to_string(static_cast<UnlockStatus>(status));
    case EventReason::kFactoryChanged: return "factory part changed";
  }
  return "unknown reason";
}

void sha256(const uint8_t* data, size_t n, uint8_t (&out)[kDigestBytes]) {
  Sha256 h;
  h.update(data, n);
  h.finish(out);
}

void add(PipelineCounters* total, const PipelineCounters& c) {
  total->frames += c.frames;
  total->solved += c.solved;
  total->not_converged += c.not_converged;
  total->digits_missing += c.digits_missing;
  total->shape_failures += c.shape_failures;
  total->registration_failures += c.registration_failures;
  total->time_backwards += c.time_backwards;
}

// The event log takes whole sectors after the two slots.
size_t log_bytes(const Flash* flash, size_t slot_bytes) {
  return flash->size() > 2 * slot_bytes ? flash->size() - 2 * slot_bytes : 0;
}

static_assert(static_cast<int>(CalibrationState::kLoaded) ==
                  fiberhand_v1_CalibrationState_CALIBRATION_STATE_LOADED &&
              static_cast<int>(CalibrationState::kUnusable) ==
                  fiberhand_v1_CalibrationState_CALIBRATION_STATE_UNUSABLE &&
              static_cast<int>(CalibrationState::kEmpty) ==
                  fiberhand_v1_CalibrationState_CALIBRATION_STATE_EMPTY,
              "CalibrationState is the proto's");
static_assert(static_cast<int>(EventKind::kBoot) == fiberhand_v1_EventKind_EVENT_BOOT &&
                  static_cast<int>(EventKind::kCalibrationWritten) ==
                      fiberhand_v1_EventKind_EVENT_CALIBRATION_WRITTEN &&
                  static_cast<int>(EventKind::kCalibrationRefused) ==
                      fiberhand_v1_EventKind_EVENT_CALIBRATION_REFUSED &&
                  static_cast<int>(EventKind::kUnlocked) == fiberhand_v1_EventKind_EVENT_UNLOCKED &&
                  static_cast<int>(EventKind::kUnlockFailed) ==
                      fiberhand_v1_EventKind_EVENT_UNLOCK_FAILED &&
                  static_cast<int>(EventKind::kReset) == fiberhand_v1_EventKind_EVENT_RESET,
              "EventKind is the proto's");
static_assert(static_cast<int>(RecordIntegrity::kVerified) ==
                  fiberhand_v1_CalibrationIntegrity_CALIBRATION_INTEGRITY_VERIFIED &&
              static_cast<int>(RecordIntegrity::kNoDigest) ==
                  fiberhand_v1_CalibrationIntegrity_CALIBRATION_INTEGRITY_NO_DIGEST &&
              static_cast<int>(RecordIntegrity::kMismatch) ==
                  fiberhand_v1_CalibrationIntegrity_CALIBRATION_INTEGRITY_MISMATCH,
              "RecordIntegrity is the proto's CalibrationIntegrity");
static_assert(kLogPage == sizeof(fiberhand_v1_EventLog{}.events) / sizeof(fiberhand_v1_DeviceEvent),
              "a page is what EventLog holds");
static_assert(kLogDigestBytes == sizeof(fiberhand_v1_DeviceEvent{}.calibration_sha256_prefix.bytes),
              "the event's digest prefix");

}  // namespace

bool decode_wavelengths(const fiberhand_v1_DeviceWavelengthFrame& in, WavelengthFrame* out) {
  if (in.shift_q8_count != kPeaks || in.valid_bits.size != (kPeaks + 7) / 8) return false;
  for (int i = 0; i < kPeaks; ++i) {
    if (in.shift_q8[i] > kMaxWireShiftQ8 || in.shift_q8[i] < -kMaxWireShiftQ8) return false;
  }
  out->t_ns = in.t_ns;
  out->present = static_cast<uint8_t>(in.present & 0x1FU);
  for (int d = 0; d < kDigits; ++d) {
    for (int k = 0; k < gen::kCores; ++k) {
      for (int g = 0; g < gen::kGratings; ++g) {
        const int i = (d * gen::kCores + k) * gen::kGratings + g;
        out->wavelengths[d][k][g] = gen::kNominal[g] + in.shift_q8[i];
        out->valid[d][k][g] = ((in.valid_bits.bytes[i / 8] >> (i % 8)) & 1U) != 0;
      }
    }
  }
  return true;
}

Device::Device(Flash* flash, size_t slot_bytes, const DeviceIdentity& identity)
    : store_(flash, slot_bytes, identity.glove_id),
      log_(flash, 2 * slot_bytes, log_bytes(flash, slot_bytes)),
      identity_(identity),
      gate_(identity.unlock_secret, identity.glove_id, identity.random),
      active_(),
      staging_(),
      active_sha256_(),
      calibration_(),
      check_(),
      model_(),
      pipeline_storage_(),
      page_(),
      last_reply_(),
      command_(),
      reply_(),
      frame_(),
      pose_() {
  identity_.unlock_secret = nullptr;  // the gate holds its own copy
}

Device::~Device() { drop_pipeline(); }

void Device::drop_pipeline() {
  if (pipeline_ != nullptr) {
    add(&retired_, pipeline_->counters());  // counters stay since boot
    pipeline_->~Pipeline();
  }
  pipeline_ = nullptr;
}

bool Device::load_active() {
  drop_pipeline();
  calibration_state_ = CalibrationState::kEmpty;
  active_sha256_valid_ = false;
  active_integrity_ = RecordIntegrity{};
  active_n_ = 0;
  unusable_reason_ = EventReason::kNone;
  unusable_status_ = 0;
  if (!store_.has_record()) return false;
  calibration_state_ = CalibrationState::kUnusable;
  size_t n = 0;
  const StoreStatus rs = store_.read(active_, sizeof active_, &n);
  if (rs != StoreStatus::kOk) {
    unusable_reason_ = EventReason::kStore;
    unusable_status_ = static_cast<uint8_t>(rs);
    return false;
  }
  active_n_ = n;
  sha256(active_, active_n_, active_sha256_);
  active_sha256_valid_ = true;
  TableStatus ts = TableStatus::kOk;
  // A record stored before the digest existed still loads (DeviceInfo says so);
  // one whose digest is there must match it.
  const CalibrationStatus cs = parse_calibration(active_, active_n_, identity_.glove_id,
                                                 &calibration_, &ts, DigestRule::kOptional);
  if (cs == CalibrationStatus::kDigestMismatch) active_integrity_ = RecordIntegrity::kMismatch;
  if (cs != CalibrationStatus::kOk) {
    // A record this firmware refuses, e.g. one an older firmware accepted.
    unusable_reason_ = cs == CalibrationStatus::kBadTable ? EventReason::kTable
                                                         : EventReason::kCalibration;
    unusable_status_ = cs == CalibrationStatus::kBadTable ? static_cast<uint8_t>(ts)
                                                         : static_cast<uint8_t>(cs);
    return false;
  }
  active_integrity_ = calibration_.integrity;
  make_ik_model(calibration_.shape, calibration_.placement, &model_);
  pipeline_ = new (pipeline_storage_) Pipeline(calibration_.tables, model_);  // no heap
  calibration_state_ = CalibrationState::kLoaded;
  return true;
}

LogRecord Device::event(EventKind kind) const {
  LogRecord e;
  e.kind = static_cast<uint8_t>(kind);
  e.uptime_ms = identity_.uptime_ms != nullptr ? identity_.uptime_ms() : 0;
  return e;
}

void Device::log(LogRecord* e) {
  if (log_.append(e) == LogStatus::kFlashError) ++stats_.log_write_failures;
}

StoreStatus Device::boot() {
  log_.mount();
  const StoreStatus s = store_.mount();
  const bool loaded = s == StoreStatus::kOk && load_active();
  LogRecord e = event(EventKind::kBoot);
  e.code = static_cast<uint8_t>(calibration_state_);
  e.reason = static_cast<uint8_t>(unusable_reason_);
  e.status = unusable_status_;
  // A loaded record's event notes whether it carried its digest.
  if (calibration_state_ == CalibrationState::kLoaded) e.status = static_cast<uint8_t>(active_integrity_);
  if (calibration_state_ != CalibrationState::kEmpty) {
    e.a = store_.sequence();
    e.b = static_cast<uint32_t>(active_n_);
    for (size_t i = 0; i < kLogDigestBytes && active_sha256_valid_; ++i) e.digest[i] = active_sha256_[i];
  }
  log(&e);
  if (s != StoreStatus::kOk) return s;
  return loaded ? StoreStatus::kOk : StoreStatus::kVerifyFailed;
}

size_t Device::handle(const uint8_t* command, size_t n, uint8_t* out, size_t cap) {
  if (cap < kLinkMaxPayload) return 0;
  ++stats_.commands;
  const uint32_t crc = crc32(command, n);
  fiberhand_v1_Reply& r = reply_;
  r = fiberhand_v1_Reply{};
  command_ = fiberhand_v1_Command{};
  pb_istream_t in = pb_istream_from_buffer(command, n);
  const bool decoded = pb_decode(&in, fiberhand_v1_Command_fields, &command_);
  if (!decoded) {
    fail(&r, fiberhand_v1_ErrorCode_ERROR_MALFORMED, "command did not decode");
  } else if (command_.id == 0) {
    // Reserved: a reply to id 0 could be all defaults, which encodes to no bytes.
    fail(&r, fiberhand_v1_ErrorCode_ERROR_MALFORMED, "command id 0 is reserved");
  } else if (has_last_ && command_.id == last_id_ && crc == last_crc_) {
    ++stats_.commands_repeated;  // a retry: the first answer, not a second execution
    for (size_t i = 0; i < last_n_; ++i) out[i] = last_reply_[i];
    return last_n_;
  } else {
    r.id = command_.id;
    execute(command_, &r);
  }
  if (r.error != fiberhand_v1_ErrorCode_ERROR_NONE) ++stats_.commands_refused;
  pb_ostream_t o = pb_ostream_from_buffer(out, cap);
  if (!pb_encode(&o, fiberhand_v1_Reply_fields, &r)) return 0;
  has_last_ = decoded;
  last_id_ = r.id;
  last_crc_ = crc;
  last_n_ = o.bytes_written;
  for (size_t i = 0; i < last_n_; ++i) last_reply_[i] = out[i];
  return o.bytes_written;
}

void Device::execute(const fiberhand_v1_Command& c, fiberhand_v1_Reply* r) {
  switch (c.which_kind) {
    case fiberhand_v1_Command_get_info_tag:
      info(r);
      break;
    case fiberhand_v1_Command_get_counters_tag:
      counters(r);
      break;
    case fiberhand_v1_Command_read_calibration_tag:
      read_calibration(c.kind.read_calibration, r);
      break;
    case fiberhand_v1_Command_write_calibration_tag:
      write_calibration(c.kind.write_calibration, r);
      break;
    case fiberhand_v1_Command_inject_tag:
      if (pipeline_ == nullptr) {
        fail(r, fiberhand_v1_ErrorCode_ERROR_NO_CALIBRATION, "no calibration stored");
      } else if (!decode_wavelengths(c.kind.inject, &frame_)) {
        fail(r, fiberhand_v1_ErrorCode_ERROR_MALFORMED,
             "wavelength frame must hold 5 x 3 x 26 peaks, shifts within 1 um");
      } else {
        r->which_kind = fiberhand_v1_Reply_pose_tag;
        solve(&r->kind.pose);
      }
      break;
    case fiberhand_v1_Command_reset_tag: {
      if (pipeline_ != nullptr) pipeline_->reset();
      gate_.lock();
      LogRecord e = event(EventKind::kReset);
      log(&e);
      break;
    }
    case fiberhand_v1_Command_get_challenge_tag: {
      uint8_t nonce[kChallengeBytes];
      const UnlockStatus s = gate_.challenge(nonce);
      if (s != UnlockStatus::kOk) {
        fail(r, s == UnlockStatus::kTooManyFailures ? fiberhand_v1_ErrorCode_ERROR_LOCKED
                                                    : fiberhand_v1_ErrorCode_ERROR_UNLOCK_FAILED,
             to_string(s));
        break;
      }
      r->which_kind = fiberhand_v1_Reply_challenge_tag;
      r->kind.challenge.nonce.size = kChallengeBytes;
      for (size_t i = 0; i < kChallengeBytes; ++i) r->kind.challenge.nonce.bytes[i] = nonce[i];
      break;
    }
    case fiberhand_v1_Command_unlock_tag: {
      const fiberhand_v1_Unlock& u = c.kind.unlock;
      const UnlockStatus s = gate_.answer(u.response.bytes, u.response.size);
      if (s != UnlockStatus::kOk) fail(r, fiberhand_v1_ErrorCode_ERROR_UNLOCK_FAILED, to_string(s));
      // Logged: answers to a challenge (at most kMaxUnlockFailures wrong ones a
      // boot). An answer without a challenge is a protocol slip, not an attempt.
      if (s == UnlockStatus::kOk || s == UnlockStatus::kWrongResponse) {
        LogRecord e = event(s == UnlockStatus::kOk ? EventKind::kUnlocked : EventKind::kUnlockFailed);
        if (s != UnlockStatus::kOk) {
          e.code = static_cast<uint8_t>(fiberhand_v1_ErrorCode_ERROR_UNLOCK_FAILED);
          e.reason = static_cast<uint8_t>(EventReason::kUnlock);
          e.status = static_cast<uint8_t>(s);
          e.a = gate_.failures();
        }
        log(&e);
      }
      break;
    }
    case fiberhand_v1_Command_get_log_tag:
      event_log(c.kind.get_log, r);
      break;
    case fiberhand_v1_Command_stream_tag:
      if (c.kind.stream.on && pipeline_ == nullptr) {
        fail(r, fiberhand_v1_ErrorCode_ERROR_NO_CALIBRATION, "no calibration stored");
        break;
      }
      streaming_ = c.kind.stream.on;
      break;
    default:
      fail(r, fiberhand_v1_ErrorCode_ERROR_UNKNOWN_COMMAND, "unknown command");
      break;
  }
}

void Device::info(fiberhand_v1_Reply* r) const {
  fiberhand_v1_DeviceInfo& info = r->kind.info;
  r->which_kind = fiberhand_v1_Reply_info_tag;
  copy_string(info.hardware_version, sizeof info.hardware_version, identity_.hardware_version);
  copy_string(info.firmware_version, sizeof info.firmware_version, identity_.firmware_version);
  copy_string(info.build_id, sizeof info.build_id, identity_.build_id);
  info.glove_id.size = kGloveIdBytes;
  for (size_t i = 0; i < kGloveIdBytes; ++i) info.glove_id.bytes[i] = identity_.glove_id[i];
  info.handedness = identity_.left ? fiberhand_v1_Handedness_HANDEDNESS_LEFT
                                   : fiberhand_v1_Handedness_HANDEDNESS_RIGHT;
  info.calibration_schema = kStoreSchema;
  info.link_max_payload = kLinkMaxPayload;
  info.calibration_state = static_cast<fiberhand_v1_CalibrationState>(calibration_state_);
  if (calibration_state_ != CalibrationState::kEmpty) {
    info.calibration_sequence = store_.sequence();
    info.calibration_bytes = static_cast<uint32_t>(active_n_);
  }
  info.calibration_integrity = static_cast<fiberhand_v1_CalibrationIntegrity>(active_integrity_);
  if (active_sha256_valid_) {
    info.calibration_sha256.size = kDigestBytes;
    for (size_t i = 0; i < kDigestBytes; ++i) info.calibration_sha256.bytes[i] = active_sha256_[i];
  }
  if (calibration_state_ == CalibrationState::kLoaded) {
    info.factory_sha256.size = kFactoryDigestBytes;
    for (size_t i = 0; i < kFactoryDigestBytes; ++i) {
      info.factory_sha256.bytes[i] = calibration_.factory_digest[i];
    }
  }
  info.boot = log_.boot();
}

void Device::counters(fiberhand_v1_Reply* r) const {
  fiberhand_v1_DeviceCounters& k = r->kind.counters;
  r->which_kind = fiberhand_v1_Reply_counters_tag;
  if (link_ != nullptr) {
    k.frames_received = link_->frames;
    k.link_oversized = link_->oversized;
    k.link_cobs_errors = link_->cobs_errors;
    k.link_length_errors = link_->length_errors;
    k.link_crc_errors = link_->crc_errors;
    k.link_lost = link_->lost;
  }
  if (link_ != nullptr) k.link_sequence_resets = link_->sequence_resets;
  PipelineCounters pc = retired_;  // since boot, across calibration commits
  if (pipeline_ != nullptr) add(&pc, pipeline_->counters());
  k.frames_processed = pc.frames;
  k.frames_solved = pc.solved;
  k.frames_not_converged = pc.not_converged;
  k.digits_missing = pc.digits_missing;
  k.shape_failures = pc.shape_failures;
  k.registration_failures = pc.registration_failures;
  k.time_backwards = pc.time_backwards;
  k.commands = stats_.commands;
  k.commands_refused = stats_.commands_refused;
  k.commands_repeated = stats_.commands_repeated;
  k.unlock_failures = gate_.failures();
  k.frames_streamed = stats_.frames_streamed;
  k.stream_frames_refused = stats_.stream_frames_refused;
  k.log_write_failures = stats_.log_write_failures;
  k.uptime_ms = identity_.uptime_ms != nullptr ? identity_.uptime_ms() : 0;
}

void Device::event_log(const fiberhand_v1_GetLog& g, fiberhand_v1_Reply* r) {
  fiberhand_v1_EventLog& out = r->kind.log;
  r->which_kind = fiberhand_v1_Reply_log_tag;
  uint32_t oldest = 0;
  const size_t n = log_.read(g.from_sequence, page_, kLogPage, &oldest);
  out.events_count = static_cast<pb_size_t>(n);
  for (size_t i = 0; i < n; ++i) render(page_[i], &out.events[i]);
  out.next_sequence = log_.next_sequence();
  out.first_sequence = oldest;
  out.capacity = static_cast<uint32_t>(log_.capacity());
  out.persistent = log_.available();
}

void Device::render(const LogRecord& e, fiberhand_v1_DeviceEvent* out) const {
  *out = fiberhand_v1_DeviceEvent{};
  out->sequence = e.sequence;
  out->boot = e.boot;
  out->uptime_ms = e.uptime_ms;
  out->kind = static_cast<fiberhand_v1_EventKind>(e.kind);
  const EventReason reason = static_cast<EventReason>(e.reason);
  const char* words = "";
  bool calibration = false;  // the record's sequence, size and digest are set
  // The words: what happened beyond the kind (which the host names).
  switch (static_cast<EventKind>(e.kind)) {
    case EventKind::kBoot: {
      const auto state = static_cast<CalibrationState>(e.code);
      out->calibration_state = static_cast<fiberhand_v1_CalibrationState>(e.code);
      calibration = state != CalibrationState::kEmpty;
      if (state == CalibrationState::kUnusable) {
        join_string(out->message, sizeof out->message, "stored calibration unusable: ",
                    reason_text(reason, e.status));
        words = nullptr;
      } else if (state == CalibrationState::kLoaded) {
        // An older firmware's boot events leave the status 0.
        const auto integrity = static_cast<RecordIntegrity>(e.status);
        words = integrity == RecordIntegrity::kNoDigest   ? "calibration loaded (no digest)"
                : integrity == RecordIntegrity::kVerified ? "calibration loaded (digest verified)"
                                                          : "calibration loaded";
      } else {
        words = "no calibration stored";
      }
      break;
    }
    case EventKind::kCalibrationWritten:
      calibration = true;
      words = reason == EventReason::kFactoryChanged ? "factory part changed (unlocked)"
                                                     : "user part only";
      break;
    case EventKind::kCalibrationRefused:
      out->error = static_cast<fiberhand_v1_ErrorCode>(e.code);
      out->calibration_bytes = e.b;
      words = reason_text(reason, e.status);
      break;
    case EventKind::kUnlocked:
      words = "for the next commit";
      break;
    case EventKind::kUnlockFailed:
      out->error = static_cast<fiberhand_v1_ErrorCode>(e.code);
      out->unlock_failures = e.a;
      words = reason_text(reason, e.status);
      break;
    case EventKind::kReset:
      words = "tracking restarts cold; unlock ended";
      break;
    default:
      words = "an event this firmware does not know";
      break;
  }
  if (words != nullptr) copy_string(out->message, sizeof out->message, words);
  if (calibration) {
    out->calibration_sequence = e.a;
    out->calibration_bytes = e.b;
  }
  bool has_digest = false;
  for (uint8_t b : e.digest) has_digest = has_digest || b != 0;
  if (has_digest) {
    out->calibration_sha256_prefix.size = kLogDigestBytes;
    for (size_t i = 0; i < kLogDigestBytes; ++i) out->calibration_sha256_prefix.bytes[i] = e.digest[i];
  }
}

void Device::read_calibration(const fiberhand_v1_ReadCalibration& rc, fiberhand_v1_Reply* r) const {
  if (pipeline_ == nullptr) {
    fail(r, fiberhand_v1_ErrorCode_ERROR_NO_CALIBRATION, "no calibration stored");
    return;
  }
  if (rc.offset > active_n_ || rc.length > kMaxChunkBytes) {
    fail(r, fiberhand_v1_ErrorCode_ERROR_MALFORMED, "read beyond the record or over 1024 bytes");
    return;
  }
  fiberhand_v1_CalibrationChunk& ch = r->kind.calibration;
  r->which_kind = fiberhand_v1_Reply_calibration_tag;
  const size_t k = active_n_ - rc.offset < rc.length ? active_n_ - rc.offset : rc.length;
  ch.offset = rc.offset;
  ch.total = static_cast<uint32_t>(active_n_);
  ch.sequence = store_.sequence();
  ch.data.size = static_cast<pb_size_t>(k);
  for (size_t i = 0; i < k; ++i) ch.data.bytes[i] = active_[rc.offset + i];
}

void Device::write_calibration(const fiberhand_v1_WriteCalibration& w, fiberhand_v1_Reply* r) {
  if (w.which_step == fiberhand_v1_WriteCalibration_begin_tag) {
    if (w.step.begin.length == 0 || w.step.begin.length > kMaxRecordBytes ||
        w.step.begin.length > store_.max_payload()) {
      refuse_write(r, fiberhand_v1_ErrorCode_ERROR_MALFORMED, EventReason::kSize, 0,
                   w.step.begin.length, false);
      return;
    }
    staging_open_ = true;
    staging_logged_ = false;
    staging_total_ = w.step.begin.length;
    staging_crc_ = w.step.begin.crc32;
    staging_received_ = 0;
  } else if (w.which_step == fiberhand_v1_WriteCalibration_chunk_tag) {
    const fiberhand_v1_WriteChunk& ch = w.step.chunk;
    if (!staging_open_ || ch.offset != staging_received_ ||
        ch.data.size > staging_total_ - staging_received_) {
      refuse_write(r, fiberhand_v1_ErrorCode_ERROR_CHUNK_OUT_OF_ORDER, EventReason::kChunk, 0,
                   static_cast<uint32_t>(staging_total_), false);
      return;
    }
    for (size_t i = 0; i < ch.data.size; ++i) staging_[staging_received_ + i] = ch.data.bytes[i];
    staging_received_ += ch.data.size;
  } else if (w.which_step == fiberhand_v1_WriteCalibration_commit_tag) {
    commit(r);
    if (r->error != fiberhand_v1_ErrorCode_ERROR_NONE) return;
  } else {
    fail(r, fiberhand_v1_ErrorCode_ERROR_MALFORMED, "write without a step");
    return;
  }
  r->which_kind = fiberhand_v1_Reply_write_tag;
  r->kind.write.received = static_cast<uint32_t>(staging_received_);
  r->kind.write.total = static_cast<uint32_t>(staging_total_);
}

void Device::refuse_write(fiberhand_v1_Reply* r, fiberhand_v1_ErrorCode code, EventReason reason,
                          uint8_t status, uint32_t bytes, bool whole) {
  fail(r, code, reason_text(reason, status));
  // One event per write: a refused begin, the first refusal of a staged
  // write, and the commit's outcome once the record is whole. Chunks with no
  // write open are not logged (nothing was being written).
  const bool staged = reason == EventReason::kChunk || reason == EventReason::kEarlyCommit;
  if (staged && (!staging_open_ || staging_logged_)) return;
  if (staged) staging_logged_ = true;
  LogRecord e = event(EventKind::kCalibrationRefused);
  e.code = static_cast<uint8_t>(code);
  e.reason = static_cast<uint8_t>(reason);
  e.status = status;
  e.b = bytes;
  if (whole) {
    uint8_t digest[kDigestBytes];
    sha256(staging_, staging_total_, digest);
    for (size_t i = 0; i < kLogDigestBytes; ++i) e.digest[i] = digest[i];
  }
  log(&e);
}

void Device::commit(fiberhand_v1_Reply* r) {
  if (!staging_open_ || staging_received_ != staging_total_) {
    refuse_write(r, fiberhand_v1_ErrorCode_ERROR_CHUNK_OUT_OF_ORDER, EventReason::kEarlyCommit, 0,
                 static_cast<uint32_t>(staging_total_), false);
    return;
  }
  staging_open_ = false;
  // The unlock covers one commit, whatever its outcome.
  const bool unlocked = gate_.unlocked();
  gate_.lock();
  if (crc32(staging_, staging_total_) != staging_crc_) {
    refuse_write(r, fiberhand_v1_ErrorCode_ERROR_CALIBRATION_INVALID, EventReason::kCrc, 0,
                 static_cast<uint32_t>(staging_total_), true);
    return;
  }
  TableStatus ts = TableStatus::kOk;
  // The record's own digest first (DigestRule::kRequired): a record corrupted
  // after the host sealed it, or never sealed, is refused before its fields.
  const CalibrationStatus cs =
      parse_calibration(staging_, staging_total_, identity_.glove_id, &check_, &ts);
  if (cs != CalibrationStatus::kOk) {
    const bool table = cs == CalibrationStatus::kBadTable;
    const bool integrity =
        cs == CalibrationStatus::kNoDigest || cs == CalibrationStatus::kDigestMismatch;
    refuse_write(r, cs == CalibrationStatus::kForeignGlove ? fiberhand_v1_ErrorCode_ERROR_FOREIGN_GLOVE
                    : integrity ? fiberhand_v1_ErrorCode_ERROR_INTEGRITY
                                : fiberhand_v1_ErrorCode_ERROR_CALIBRATION_INVALID,
                 table ? EventReason::kTable : EventReason::kCalibration,
                 table ? static_cast<uint8_t>(ts) : static_cast<uint8_t>(cs),
                 static_cast<uint32_t>(staging_total_), true);
    return;
  }
  // Without the station's unlock only the user-level part may change.
  const bool factory_same =
      pipeline_ != nullptr && equal_constant_time(check_.factory_digest, calibration_.factory_digest,
                                                  kFactoryDigestBytes);
  if (!factory_same && !unlocked) {
    refuse_write(r, fiberhand_v1_ErrorCode_ERROR_LOCKED, EventReason::kLocked, 0,
                 static_cast<uint32_t>(staging_total_), true);
    return;
  }
  const StoreStatus st = store_.write(staging_, staging_total_);
  if (st != StoreStatus::kOk || !load_active()) {
    // A record the store took but that does not load again did not verify.
    const StoreStatus why = st != StoreStatus::kOk ? st : StoreStatus::kVerifyFailed;
    load_active();  // the old record, if the store kept it
    refuse_write(r, fiberhand_v1_ErrorCode_ERROR_FLASH, EventReason::kStore,
                 static_cast<uint8_t>(why), static_cast<uint32_t>(staging_total_), true);
    return;
  }
  r->kind.write.sequence = store_.sequence();
  LogRecord e = event(EventKind::kCalibrationWritten);
  e.reason = static_cast<uint8_t>(factory_same ? EventReason::kNone : EventReason::kFactoryChanged);
  e.a = store_.sequence();
  e.b = static_cast<uint32_t>(active_n_);
  for (size_t i = 0; i < kLogDigestBytes; ++i) e.digest[i] = active_sha256_[i];
  log(&e);
}

void Device::solve(fiberhand_v1_PoseFrame* p) {
  pipeline_->process(frame_, &pose_);
  *p = fiberhand_v1_PoseFrame{};
  p->t_ns = pose_.t_ns;
  p->solved = pose_.solved;
  p->converged = pose_.converged;
  p->iterations = pose_.iterations;
  p->status_count = p->detail_count = p->start_index_count = p->digit_rms_q16_count = kDigits;
  for (int d = 0; d < kDigits; ++d) {
    p->status[d] = static_cast<uint32_t>(pose_.status[d]);
    p->detail[d] = pose_.detail[d];
    p->start_index[d] = pose_.start_index[d];
    p->digit_rms_q16[d] = pose_.digit_rms[d].raw;
  }
  p->theta_count = kParameters;
  for (int q = 0; q < kParameters; ++q) p->theta[q] = pose_.theta[q];
  p->landmarks_q16_count = 3 * kLandmarks;
  for (int l = 0; l < kLandmarks; ++l) {
    p->landmarks_q16[3 * l] = pose_.landmarks[l].x.raw;
    p->landmarks_q16[3 * l + 1] = pose_.landmarks[l].y.raw;
    p->landmarks_q16[3 * l + 2] = pose_.landmarks[l].z.raw;
  }
}

size_t Device::stream_frame(const uint8_t* message, size_t n, uint8_t* out, size_t cap) {
  // The command buffer's inject member holds the frame: no second 1.6 KB buffer.
  fiberhand_v1_DeviceWavelengthFrame& wire = command_.kind.inject;
  wire = fiberhand_v1_DeviceWavelengthFrame{};
  pb_istream_t in = pb_istream_from_buffer(message, n);
  if (!streaming_ || pipeline_ == nullptr ||
      !pb_decode(&in, fiberhand_v1_DeviceWavelengthFrame_fields, &wire) ||
      !decode_wavelengths(wire, &frame_)) {
    ++stats_.stream_frames_refused;
    return 0;
  }
  fiberhand_v1_PoseFrame& p = reply_.kind.pose;
  solve(&p);
  pb_ostream_t o = pb_ostream_from_buffer(out, cap);
  if (!pb_encode(&o, fiberhand_v1_PoseFrame_fields, &p)) return 0;
  ++stats_.frames_streamed;
  return o.bytes_written;
}

}  // namespace fh
