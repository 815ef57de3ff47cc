#include "usb/usb_device.hpp"

#include <initializer_list>

namespace fh {
namespace {

// USB 2.0 table 9-4 (request codes), 9-5 (descriptor types); LPM ECN (BOS).
constexpr uint8_t kGetStatus = 0x00;
constexpr uint8_t kSetAddress = 0x05;
constexpr uint8_t kGetDescriptor = 0x06;
constexpr uint8_t kGetConfiguration = 0x08;
constexpr uint8_t kSetConfiguration = 0x09;
constexpr uint8_t kTypeDevice = 0x01;
constexpr uint8_t kTypeConfiguration = 0x02;
constexpr uint8_t kTypeString = 0x03;
constexpr uint8_t kTypeInterface = 0x04;
constexpr uint8_t kTypeEndpoint = 0x05;
constexpr uint8_t kTypeBos = 0x0F;
constexpr uint8_t kTypeDeviceCapability = 0x10;
constexpr uint8_t kCapabilityUsb20Extension = 0x02;
constexpr uint8_t kCapabilityPlatform = 0x05;
// bmRequestType: direction | type | recipient.
constexpr uint8_t kInStandardDevice = 0x80;
constexpr uint8_t kOutStandardDevice = 0x00;
constexpr uint8_t kInVendorDevice = 0xC0;
constexpr uint16_t kLangEnglishUs = 0x0409;
constexpr uint8_t kStringManufacturer = 1;
constexpr uint8_t kStringProduct = 2;
constexpr uint8_t kStringSerial = 3;
constexpr char kManufacturer[] = "fiberhand";
constexpr char kProduct[] = "fiberhand glove link";

// Microsoft OS 2.0 Descriptors Specification, tables 1-10.
constexpr uint32_t kWindows81 = 0x06030000;  // dwWindowsVersion: the first with MS OS 2.0
constexpr uint16_t kMsOsSetHeader = 0x00;
constexpr uint16_t kMsOsCompatibleId = 0x03;
constexpr uint16_t kMsOsRegistryProperty = 0x04;
constexpr uint16_t kRegMultiSz = 0x07;
constexpr char kPropertyName[] = "DeviceInterfaceGUIDs";
// {D8DD60DF-4589-4CC7-9CD2-659D9E648A9F}, as its bytes go on the wire
// (first three fields little-endian).
constexpr uint8_t kMsOsPlatformUuid[16] = {0xDF, 0x60, 0xDD, 0xD8, 0x89, 0x45, 0xC7, 0x4C,
                                           0x9C, 0xD2, 0x65, 0x9D, 0x9E, 0x64, 0x8A, 0x9F};

template <size_t N>
constexpr size_t text_length(const char (&)[N]) {
  return N - 1;  // a literal's characters without its NUL
}

constexpr size_t kDeviceBytes = 18;
constexpr size_t kConfigurationBytes = 9 + 9 + 7 + 7;  // configuration, interface, 2 endpoints
constexpr size_t kPlatformBytes = 28;
constexpr size_t kBosBytes = 5 + 7 + kPlatformBytes;
// Registry property: 4 u16 fields, the name and the data (UTF-16LE with the
// terminating NUL; REG_MULTI_SZ ends with a second one).
constexpr size_t kPropertyNameBytes = 2 * (text_length(kPropertyName) + 1);
constexpr size_t kPropertyDataBytes = 2 * (text_length(kUsbInterfaceGuid) + 2);
constexpr size_t kPropertyBytes = 8 + kPropertyNameBytes + 2 + kPropertyDataBytes;
constexpr size_t kMsOsSetBytes = 10 + 20 + kPropertyBytes;

// Little-endian bytes assembled at compile time.
template <size_t N>
struct Blob {
  uint8_t data[N] = {};
  size_t at = 0;
  constexpr void u8(uint32_t v) { data[at++] = static_cast<uint8_t>(v & 0xFFu); }
  constexpr void u16(uint32_t v) {
    u8(v);
    u8(v >> 8);
  }
  constexpr void u32(uint32_t v) {
    u16(v & 0xFFFFu);
    u16(v >> 16);
  }
  constexpr void utf16(const char* s, size_t n) {
    for (size_t i = 0; i < n; ++i) u16(static_cast<uint8_t>(s[i]));
  }
};

constexpr Blob<kDeviceBytes> make_device() {
  Blob<kDeviceBytes> b;
  b.u8(kDeviceBytes);
  b.u8(kTypeDevice);
  b.u16(0x0210);  // bcdUSB 2.1: hosts read the BOS descriptor of 2.01 and later
  b.u8(0x00);     // bDeviceClass: per interface
  b.u8(0x00);
  b.u8(0x00);
  b.u8(kUsbMaxPacket);
  b.u16(kUsbVendorId);
  b.u16(kUsbProductId);
  b.u16(kUsbDeviceRelease);
  b.u8(kStringManufacturer);
  b.u8(kStringProduct);
  b.u8(kStringSerial);
  b.u8(1);  // bNumConfigurations
  return b;
}

constexpr Blob<kConfigurationBytes> make_configuration() {
  Blob<kConfigurationBytes> b;
  b.u8(9);
  b.u8(kTypeConfiguration);
  b.u16(kConfigurationBytes);  // wTotalLength
  b.u8(1);                     // bNumInterfaces
  b.u8(kUsbConfigurationValue);
  b.u8(0);     // iConfiguration
  b.u8(0x80);  // bmAttributes: bus powered (D7 is reserved, set to one)
  b.u8(50);    // bMaxPower: 100 mA in 2 mA units
  b.u8(9);
  b.u8(kTypeInterface);
  b.u8(kUsbInterface);
  b.u8(0);  // bAlternateSetting
  b.u8(2);  // bNumEndpoints
  b.u8(0xFF);  // vendor specific
  b.u8(0x00);
  b.u8(0x00);
  b.u8(0);  // iInterface
  for (uint8_t address : {kUsbEndpointOut, kUsbEndpointIn}) {
    b.u8(7);
    b.u8(kTypeEndpoint);
    b.u8(address);
    b.u8(0x02);  // bulk
    b.u16(kUsbMaxPacket);
    b.u8(0);  // bInterval: unused for full-speed bulk
  }
  return b;
}

constexpr Blob<kBosBytes> make_bos() {
  Blob<kBosBytes> b;
  b.u8(5);
  b.u8(kTypeBos);
  b.u16(kBosBytes);
  b.u8(2);  // bNumDeviceCaps
  // USB 2.0 Extension (required with bcdUSB 2.01+): no LPM.
  b.u8(7);
  b.u8(kTypeDeviceCapability);
  b.u8(kCapabilityUsb20Extension);
  b.u32(0);
  // Platform capability: MS OS 2.0 descriptor set information.
  b.u8(kPlatformBytes);
  b.u8(kTypeDeviceCapability);
  b.u8(kCapabilityPlatform);
  b.u8(0);  // bReserved
  for (uint8_t byte : kMsOsPlatformUuid) b.u8(byte);
  b.u32(kWindows81);
  b.u16(kMsOsSetBytes);
  b.u8(kMsOsVendorCode);
  b.u8(0);  // bAltEnumCode: no alternate enumeration
  return b;
}

constexpr Blob<kMsOsSetBytes> make_ms_os_set() {
  Blob<kMsOsSetBytes> b;
  b.u16(10);
  b.u16(kMsOsSetHeader);
  b.u32(kWindows81);
  b.u16(kMsOsSetBytes);
  // A single-interface device: the features apply to the whole device, no
  // configuration or function subset headers.
  b.u16(20);
  b.u16(kMsOsCompatibleId);
  for (char c : {'W', 'I', 'N', 'U', 'S', 'B', '\0', '\0'}) b.u8(static_cast<uint8_t>(c));
  for (int i = 0; i < 8; ++i) b.u8(0);  // SubCompatibleID
  b.u16(kPropertyBytes);
  b.u16(kMsOsRegistryProperty);
  b.u16(kRegMultiSz);
  b.u16(kPropertyNameBytes);
  b.utf16(kPropertyName, text_length(kPropertyName) + 1);
  b.u16(kPropertyDataBytes);
  b.utf16(kUsbInterfaceGuid, text_length(kUsbInterfaceGuid));
  b.u16(0);
  b.u16(0);
  return b;
}

constexpr Blob<kDeviceBytes> kDevice = make_device();
constexpr Blob<kConfigurationBytes> kConfiguration = make_configuration();
constexpr Blob<kBosBytes> kBos = make_bos();
constexpr Blob<kMsOsSetBytes> kMsOsSet = make_ms_os_set();
static_assert(kDevice.at == kDeviceBytes && kConfiguration.at == kConfigurationBytes &&
                  kBos.at == kBosBytes && kMsOsSet.at == kMsOsSetBytes,
              "every descriptor byte written");
static_assert(kMsOsSetBytes <= kUsbMaxControlBytes, "the MS OS 2.0 set fits one reply");

UsbControlResult data_reply(const UsbState& state, const uint8_t* bytes, size_t size,
                            uint16_t requested, uint8_t* out) {
  UsbControlResult r;
  r.status = UsbControlStatus::kData;
  r.next = state;
  r.length = static_cast<uint16_t>(size < requested ? size : requested);
  for (size_t i = 0; i < r.length; ++i) out[i] = bytes[i];
  return r;
}

// A string descriptor (bLength, 3, UTF-16LE) of ASCII text into out.
size_t string_descriptor(const char* text, size_t n, uint8_t* out) {
  out[0] = static_cast<uint8_t>(2 + 2 * n);
  out[1] = kTypeString;
  for (size_t i = 0; i < n; ++i) {
    out[2 + 2 * i] = static_cast<uint8_t>(text[i]);
    out[3 + 2 * i] = 0;
  }
  return 2 + 2 * n;
}

bool printable_serial(const UsbIdentity& id) {
  if (id.serial == nullptr || id.serial_length == 0 || id.serial_length > kUsbMaxSerialChars)
    return false;
  for (size_t i = 0; i < id.serial_length; ++i)
    if (id.serial[i] < 0x20 || id.serial[i] > 0x7E) return false;
  return true;
}

UsbControlResult get_descriptor(const UsbIdentity& id, const UsbState& state,
                                const UsbSetup& setup, uint8_t* out) {
  const uint8_t type = static_cast<uint8_t>(setup.value >> 8);
  const uint8_t index = static_cast<uint8_t>(setup.value & 0xFFu);
  UsbControlResult stall;
  stall.next = state;
  if (type == kTypeDevice && index == 0)
    return data_reply(state, kDevice.data, kDeviceBytes, setup.length, out);
  if (type == kTypeConfiguration && index == 0)
    return data_reply(state, kConfiguration.data, kConfigurationBytes, setup.length, out);
  if (type == kTypeBos && index == 0)
    return data_reply(state, kBos.data, kBosBytes, setup.length, out);
  if (type != kTypeString) return stall;
  uint8_t text[2 + 2 * kUsbMaxSerialChars];
  size_t n = 0;
  if (index == 0) {
    text[0] = 4;
    text[1] = kTypeString;
    text[2] = static_cast<uint8_t>(kLangEnglishUs & 0xFFu);
    text[3] = static_cast<uint8_t>(kLangEnglishUs >> 8);
    n = 4;
  } else if (setup.index != kLangEnglishUs) {
    return stall;
  } else if (index == kStringManufacturer) {
    n = string_descriptor(kManufacturer, text_length(kManufacturer), text);
  } else if (index == kStringProduct) {
    n = string_descriptor(kProduct, text_length(kProduct), text);
  } else if (index == kStringSerial && printable_serial(id)) {
    n = string_descriptor(reinterpret_cast<const char*>(id.serial), id.serial_length, text);
  } else {
    return stall;
  }
  return data_reply(state, text, n, setup.length, out);
}

}  // namespace

UsbSetup parse_setup(const uint8_t (&raw)[8]) {
  UsbSetup s;
  s.request_type = raw[0];
  s.request = raw[1];
  s.value = static_cast<uint16_t>(raw[2] | raw[3] << 8);
  s.index = static_cast<uint16_t>(raw[4] | raw[5] << 8);
  s.length = static_cast<uint16_t>(raw[6] | raw[7] << 8);
  return s;
}

UsbControlResult usb_handle_setup(const UsbIdentity& identity, const UsbState& state,
                                  const UsbSetup& setup, uint8_t* out, size_t cap) {
  UsbControlResult stall;
  stall.next = state;
  if (out == nullptr || cap < kUsbMaxControlBytes) return stall;
  const bool no_data = setup.index == 0 && setup.length == 0;
  if (setup.request_type == kInStandardDevice) {
    if (setup.request == kGetDescriptor) return get_descriptor(identity, state, setup, out);
    if (setup.request == kGetStatus && setup.value == 0 && setup.index == 0) {
      const uint8_t status[2] = {0, 0};  // bus powered, no remote wakeup
      return data_reply(state, status, 2, setup.length, out);
    }
    if (setup.request == kGetConfiguration && setup.value == 0 && setup.index == 0)
      return data_reply(state, &state.configuration, 1, setup.length, out);
    return stall;
  }
  if (setup.request_type == kOutStandardDevice) {
    UsbControlResult ok;
    ok.status = UsbControlStatus::kData;
    ok.next = state;
    // SET_ADDRESS in the configured state is unspecified (9.4.6): refused.
    if (setup.request == kSetAddress && no_data && setup.value <= 127 &&
        state.configuration == 0) {
      ok.next.address = static_cast<uint8_t>(setup.value);
      return ok;
    }
    // SET_CONFIGURATION in the default state is unspecified (9.4.7): refused.
    if (setup.request == kSetConfiguration && no_data && state.address != 0 &&
        (setup.value == 0 || setup.value == kUsbConfigurationValue)) {
      ok.next.configuration = static_cast<uint8_t>(setup.value);
      return ok;
    }
    return stall;
  }
  if (setup.request_type == kInVendorDevice && setup.request == kMsOsVendorCode &&
      setup.value == 0 && setup.index == kMsOsDescriptorIndex)
    return data_reply(state, kMsOsSet.data, kMsOsSetBytes, setup.length, out);
  return stall;
}

UsbBytes usb_ms_os_descriptor_set() { return {kMsOsSet.data, kMsOsSetBytes}; }

}  // namespace fh
