// The device's USB face (full speed, 64-byte packets: the Cortex-M33 parts we
// target have an FS device controller): descriptors and the control
// requests on endpoint 0, free of I/O. The link's byte stream
// (firmware/link/frame.hpp) goes over one vendor-class interface (0xFF) with
// a bulk OUT (0x01) and a bulk IN (0x81) endpoint. A BOS descriptor carries
// the Microsoft OS 2.0 platform capability and the vendor request
// (kMsOsVendorCode, wIndex 7) returns the MS OS 2.0 descriptor set
// (compatible ID "WINUSB", a DeviceInterfaceGUIDs registry property), so
// Windows 8.1 and later bind WinUSB without a driver install.
//
// VID 0x1209 (pid.codes) with PID 0x0001, the pid.codes *test* PID: a
// placeholder for the bench; pid.codes grants open hardware its own PID and
// no glove ships with 0x0001.
//
// Specs: USB 2.0 chapter 9 (descriptors, standard requests), the USB 2.0 LPM
// ECN (BOS, USB 2.0 Extension), Microsoft OS 2.0 Descriptors Specification.
#pragma once

#include <cstddef>
#include <cstdint>

namespace fh {

constexpr uint16_t kUsbVendorId = 0x1209;   // pid.codes
constexpr uint16_t kUsbProductId = 0x0001;  // pid.codes test PID (placeholder, see above)
constexpr uint16_t kUsbDeviceRelease = 0x0100;
constexpr uint8_t kUsbMaxPacket = 64;  // EP0 and both bulk endpoints (full speed)
constexpr uint8_t kUsbInterface = 0;
constexpr uint8_t kUsbEndpointOut = 0x01;
constexpr uint8_t kUsbEndpointIn = 0x81;
constexpr uint8_t kUsbConfigurationValue = 1;
constexpr uint8_t kMsOsVendorCode = 0x20;          // bRequest of the MS OS 2.0 request
constexpr uint16_t kMsOsDescriptorIndex = 0x07;    // its wIndex (MS_OS_20_DESCRIPTOR_INDEX)
constexpr size_t kUsbMaxSerialChars = 32;          // the glove id (16 bytes) fits
constexpr size_t kUsbMaxControlBytes = 256;        // largest data stage the device sends
// The interface GUID Windows registers for the WinUSB interface (fiberhand's own).
constexpr char kUsbInterfaceGuid[] = "{47FE57F2-C7B7-493B-A981-762F90AC1CE8}";

// An 8-byte SETUP packet, little-endian fields as on the wire.
struct UsbSetup {
  uint8_t request_type = 0;  // bmRequestType
  uint8_t request = 0;       // bRequest
  uint16_t value = 0;        // wValue
  uint16_t index = 0;        // wIndex
  uint16_t length = 0;       // wLength
};
UsbSetup parse_setup(const uint8_t (&raw)[8]);

// What the bus layer keeps between requests.
struct UsbState {
  uint8_t address = 0;        // 0 = default state
  uint8_t configuration = 0;  // 0 = address state, kUsbConfigurationValue = configured
};

enum class UsbControlStatus : uint8_t {
  kData,   // IN data stage of `length` bytes (0: status stage only), or OUT request accepted
  kStall,  // request error: STALL the data or status stage
};

struct UsbControlResult {
  UsbControlStatus status = UsbControlStatus::kStall;
  uint16_t length = 0;  // bytes written to out, at most the request's wLength
  UsbState next;        // the state after the status stage (SET_ADDRESS takes effect then)
};

// The device's strings: manufacturer and product are fixed, the serial
// number is the glove id (ASCII, 1..kUsbMaxSerialChars bytes; anything else
// makes the serial string request STALL).
struct UsbIdentity {
  const uint8_t* serial = nullptr;
  size_t serial_length = 0;
};

// One SETUP packet: GET_DESCRIPTOR (device, configuration, string, BOS),
// GET_STATUS and GET_CONFIGURATION of the device, SET_ADDRESS,
// SET_CONFIGURATION (0 or 1), the MS OS 2.0 vendor request; STALL for
// everything else (a full-speed-only device stalls DEVICE_QUALIFIER too).
// Descriptors are truncated to wLength, as a host's first 8-byte read of the
// device descriptor expects. `out` must hold kUsbMaxControlBytes (or the
// reply STALLs). A pure function of its arguments: constant work (at most
// 256 bytes copied), no allocation.
UsbControlResult usb_handle_setup(const UsbIdentity& identity, const UsbState& state,
                                  const UsbSetup& setup, uint8_t* out, size_t cap);

// The MS OS 2.0 descriptor set (its size is in the BOS descriptor), for tests.
struct UsbBytes {
  const uint8_t* data;
  size_t size;
};
UsbBytes usb_ms_os_descriptor_set();

}  // namespace fh
