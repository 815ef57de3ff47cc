// libfh_usb_x86.so: the firmware's USB control endpoint (usb/usb_device.hpp)
// behind a C ABI, so the emulated USB device of the HIL tests
// (hil_tests/usb_emulator/) answers every SETUP packet and serves every
// descriptor with the firmware's own code, not a copy.
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "usb/usb_device.hpp"

extern "C" {

// One SETUP packet: the data stage's length (>= 0) written to out, or -1 for
// a STALL. *address and *configuration are the device state, updated as
// after the status stage. serial: the glove id, NUL-terminated.
__attribute__((visibility("default"))) int fh_usb_control(const uint8_t* setup,
                                                          const char* serial,
                                                          uint8_t* address,
                                                          uint8_t* configuration,
                                                          uint8_t* out, size_t cap) {
  if (setup == nullptr || serial == nullptr || address == nullptr || configuration == nullptr)
    return -1;
  uint8_t raw[8];
  std::memcpy(raw, setup, sizeof raw);
  fh::UsbIdentity id;
  id.serial = reinterpret_cast<const uint8_t*>(serial);
  id.serial_length = strnlen(serial, fh::kUsbMaxSerialChars + 1);
  fh::UsbState state;
  state.address = *address;
  state.configuration = *configuration;
  const fh::UsbControlResult r = fh::usb_handle_setup(id, state, fh::parse_setup(raw), out, cap);
  if (r.status == fh::UsbControlStatus::kStall) return -1;
  *address = r.next.address;
  *configuration = r.next.configuration;
  return r.length;
}

}  // extern "C"
