// The device's side of the link, free of I/O: bytes in one at a time, whole
// frames out. Type-1 frames are Commands (Device::handle, answered with a
// type-2 Reply), type-4 frames streamed wavelength frames (Device::stream_frame,
// answered with a type-3 pose while streaming), and a frame dropped as damaged
// gets an empty type-5 NAK so the host resends at once. Other types are
// counted as received and not answered. Both device mains (x86 TCP, MPS2 UART)
// run this loop over their own byte transport.
#pragma once

#include <cstddef>
#include <cstdint>

#include "device/device.hpp"
#include "link/frame.hpp"

namespace fh {

class LinkServer {
 public:
  // Reports the reader's link counters through the device's DeviceCounters.
  explicit LinkServer(Device* device);
  LinkServer(const LinkServer&) = delete;
  LinkServer& operator=(const LinkServer&) = delete;

  // Feed one received byte; returns the size of the frame to send now
  // (delimiter included, in wire()), or 0. Cost: one FrameReader step, plus a
  // whole command or pipeline frame when the byte completes one.
  size_t push(uint8_t byte);
  const uint8_t* wire() const { return wire_; }
  const LinkCounters& counters() const { return reader_.counters(); }

 private:
  Device* device_;
  FrameReader reader_;
  uint16_t sequence_ = 0;
  uint8_t reply_[kLinkMaxPayload];
  uint8_t wire_[kLinkMaxEncoded];
};

}  // namespace fh
