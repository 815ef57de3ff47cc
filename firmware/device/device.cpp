#include "device/device.hpp"

#include <new>

#include <pb_decode.h>
#include <pb_encode.h>

#include "common/crc32.hpp"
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

void fail(fiberhand_v1_Reply* r, fiberhand_v1_ErrorCode code, const char* message) {
  r->error = code;
  copy_string(r->message, sizeof r->message, message);
  r->which_kind = 0;
}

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
      identity_(identity),
      gate_(identity.unlock_secret, identity.glove_id, identity.random),
      active_(),
      staging_(),
      calibration_(),
      check_(),
      model_(),
      pipeline_storage_(),
      last_reply_(),
      command_(),
      reply_(),
      frame_(),
      pose_() {
  identity_.unlock_secret = nullptr;  // the gate holds its own copy
}

Device::~Device() { drop_pipeline(); }

void Device::drop_pipeline() {
  if (pipeline_ != nullptr) pipeline_->~Pipeline();
  pipeline_ = nullptr;
}

bool Device::load_active() {
  drop_pipeline();
  size_t n = 0;
  if (store_.read(active_, sizeof active_, &n) != StoreStatus::kOk) return false;
  active_n_ = n;
  TableStatus ts = TableStatus::kOk;
  if (parse_calibration(active_, active_n_, identity_.glove_id, &calibration_, &ts) !=
      CalibrationStatus::kOk) {
    return false;
  }
  make_ik_model(calibration_.shape, calibration_.placement, &model_);
  pipeline_ = new (pipeline_storage_) Pipeline(calibration_.tables, model_);  // no heap
  return true;
}

StoreStatus Device::boot() {
  const StoreStatus s = store_.mount();
  if (s != StoreStatus::kOk) return s;
  return load_active() ? StoreStatus::kOk : StoreStatus::kVerifyFailed;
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
    case fiberhand_v1_Command_reset_tag:
      if (pipeline_ != nullptr) pipeline_->reset();
      gate_.lock();
      break;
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
      break;
    }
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
  if (pipeline_ != nullptr) {
    const PipelineCounters& pc = pipeline_->counters();
    k.frames_solved = pc.solved;
    k.frames_not_converged = pc.not_converged;
    k.digits_missing = pc.digits_missing;
    k.shape_failures = pc.shape_failures;
    k.registration_failures = pc.registration_failures;
  }
  k.commands_refused = stats_.commands_refused;
  k.commands_repeated = stats_.commands_repeated;
  k.unlock_failures = gate_.failures();
  k.frames_streamed = stats_.frames_streamed;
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
      fail(r, fiberhand_v1_ErrorCode_ERROR_MALFORMED, "calibration size out of range");
      return;
    }
    staging_open_ = true;
    staging_total_ = w.step.begin.length;
    staging_crc_ = w.step.begin.crc32;
    staging_received_ = 0;
  } else if (w.which_step == fiberhand_v1_WriteCalibration_chunk_tag) {
    const fiberhand_v1_WriteChunk& ch = w.step.chunk;
    if (!staging_open_ || ch.offset != staging_received_ ||
        ch.data.size > staging_total_ - staging_received_) {
      fail(r, fiberhand_v1_ErrorCode_ERROR_CHUNK_OUT_OF_ORDER,
           "chunk out of order or past the announced size");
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

void Device::commit(fiberhand_v1_Reply* r) {
  if (!staging_open_ || staging_received_ != staging_total_) {
    fail(r, fiberhand_v1_ErrorCode_ERROR_CHUNK_OUT_OF_ORDER, "commit before the last chunk");
    return;
  }
  staging_open_ = false;
  // The unlock covers one commit, whatever its outcome.
  const bool unlocked = gate_.unlocked();
  gate_.lock();
  if (crc32(staging_, staging_total_) != staging_crc_) {
    fail(r, fiberhand_v1_ErrorCode_ERROR_CALIBRATION_INVALID, "calibration CRC mismatch");
    return;
  }
  TableStatus ts = TableStatus::kOk;
  const CalibrationStatus cs =
      parse_calibration(staging_, staging_total_, identity_.glove_id, &check_, &ts);
  if (cs != CalibrationStatus::kOk) {
    fail(r, cs == CalibrationStatus::kForeignGlove ? fiberhand_v1_ErrorCode_ERROR_FOREIGN_GLOVE
                                                    : fiberhand_v1_ErrorCode_ERROR_CALIBRATION_INVALID,
         cs == CalibrationStatus::kBadTable ? to_string(ts) : to_string(cs));
    return;
  }
  // Without the station's unlock only the user-level part may change.
  const bool factory_same =
      pipeline_ != nullptr && equal_constant_time(check_.factory_digest, calibration_.factory_digest,
                                                  kFactoryDigestBytes);
  if (!factory_same && !unlocked) {
    fail(r, fiberhand_v1_ErrorCode_ERROR_LOCKED,
         "factory calibration is write-protected: unlock with the station key");
    return;
  }
  const StoreStatus st = store_.write(staging_, staging_total_);
  if (st != StoreStatus::kOk || !load_active()) {
    fail(r, fiberhand_v1_ErrorCode_ERROR_FLASH, to_string(st));
    load_active();  // the old record, if the store kept it
    return;
  }
  r->kind.write.sequence = store_.sequence();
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
