#include "device/link_server.hpp"

namespace fh {
namespace {

size_t link_errors(const LinkCounters& c) {
  return size_t{c.oversized} + c.cobs_errors + c.length_errors + c.crc_errors;
}

}  // namespace

LinkServer::LinkServer(Device* device) : device_(device), reply_(), wire_() {
  device_->set_link_counters(&reader_.counters());
}

size_t LinkServer::push(uint8_t byte) {
  const size_t errors = link_errors(reader_.counters());
  if (!reader_.push(byte)) {
    if (link_errors(reader_.counters()) == errors) return 0;
    return encode_frame(sequence_++, kFrameNak, nullptr, 0, wire_, sizeof wire_);
  }
  const Frame& f = reader_.frame();
  if (f.type == kFrameCommand) {
    const size_t r = device_->handle(f.payload, f.length, reply_, sizeof reply_);
    return encode_frame(sequence_++, kFrameReply, reply_, r, wire_, sizeof wire_);
  }
  if (f.type == kFrameWavelengths) {
    const size_t r = device_->stream_frame(f.payload, f.length, reply_, sizeof reply_);
    if (r > 0) return encode_frame(sequence_++, kFramePose, reply_, r, wire_, sizeof wire_);
  }
  return 0;
}

}  // namespace fh
