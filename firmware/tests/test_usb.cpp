// The USB descriptors and control requests against the specs' numbers: USB
// 2.0 chapter 9 field offsets, wTotalLength of the configuration and the BOS
// descriptor, the MS OS 2.0 header and feature sizes, UTF-16LE strings, and
// the requests a host sends during enumeration.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "tests/no_heap.hpp"
#include "usb/usb_device.hpp"

namespace {

using Bytes = std::vector<uint8_t>;

const char kSerial[] = "FH-L1-0007";

fh::UsbIdentity identity(const char* serial = kSerial) {
  fh::UsbIdentity id;
  id.serial = reinterpret_cast<const uint8_t*>(serial);
  id.serial_length = std::strlen(serial);
  return id;
}

fh::UsbState configured() {
  fh::UsbState s;
  s.address = 5;
  s.configuration = 1;
  return s;
}

struct Reply {
  bool stall;
  Bytes data;
  fh::UsbState next;
};

Reply request(uint8_t type, uint8_t req, uint16_t value, uint16_t index, uint16_t length,
              fh::UsbState state = configured(), const fh::UsbIdentity& id = identity()) {
  const uint8_t raw[8] = {type, req,
                          static_cast<uint8_t>(value & 0xFF), static_cast<uint8_t>(value >> 8),
                          static_cast<uint8_t>(index & 0xFF), static_cast<uint8_t>(index >> 8),
                          static_cast<uint8_t>(length & 0xFF), static_cast<uint8_t>(length >> 8)};
  uint8_t out[fh::kUsbMaxControlBytes];
  const fh::UsbControlResult r = fh::usb_handle_setup(id, state, fh::parse_setup(raw), out,
                                                      sizeof out);
  Reply reply{r.status == fh::UsbControlStatus::kStall, Bytes(out, out + r.length), r.next};
  return reply;
}

Reply get_descriptor(uint8_t type, uint8_t index, uint16_t length, uint16_t lang = 0) {
  return request(0x80, 0x06, static_cast<uint16_t>(type << 8 | index), lang, length);
}

unsigned u16(const Bytes& b, size_t at) {
  return static_cast<unsigned>(b.at(at)) | static_cast<unsigned>(b.at(at + 1)) << 8;
}
unsigned long u32(const Bytes& b, size_t at) {
  return u16(b, at) | static_cast<unsigned long>(u16(b, at + 2)) << 16;
}

Bytes utf16le(const std::string& s) {
  Bytes out;
  for (char c : s) {
    out.push_back(static_cast<uint8_t>(c));
    out.push_back(0);
  }
  return out;
}

// A GUID's 16 bytes as they go on the wire (RFC 4122 fields, the first three
// little-endian), parsed from its text: independent of the firmware's table.
Bytes guid_bytes(const std::string& text) {
  std::string hex;
  for (char c : text)
    if (c != '-' && c != '{' && c != '}') hex += c;
  Bytes be;
  for (size_t i = 0; i < 32; i += 2)
    be.push_back(static_cast<uint8_t>(std::stoul(hex.substr(i, 2), nullptr, 16)));
  return {be[3], be[2], be[1], be[0], be[5], be[4], be[7], be[6],
          be[8], be[9], be[10], be[11], be[12], be[13], be[14], be[15]};
}

TEST(UsbDescriptors, DeviceDescriptorFields) {
  const Reply r = get_descriptor(1, 0, 64);
  ASSERT_FALSE(r.stall);
  const Bytes& d = r.data;
  ASSERT_EQ(d.size(), 18u);
  EXPECT_EQ(d[0], 18);      // bLength
  EXPECT_EQ(d[1], 1);       // DEVICE
  EXPECT_EQ(u16(d, 2), 0x0210u);  // bcdUSB 2.1 (BOS)
  EXPECT_EQ(d[4], 0);       // class per interface
  EXPECT_EQ(d[7], 64);      // bMaxPacketSize0
  EXPECT_EQ(u16(d, 8), 0x1209u);
  EXPECT_EQ(u16(d, 10), 0x0001u);
  EXPECT_EQ(d[14], 1);
  EXPECT_EQ(d[15], 2);
  EXPECT_EQ(d[16], 3);
  EXPECT_EQ(d[17], 1);      // bNumConfigurations
  // The host's first request reads only bMaxPacketSize0: 8 bytes.
  EXPECT_EQ(get_descriptor(1, 0, 8).data, Bytes(d.begin(), d.begin() + 8));
}

TEST(UsbDescriptors, ConfigurationWithOneVendorInterfaceAndTwoBulkEndpoints) {
  const Bytes head = get_descriptor(2, 0, 9).data;  // hosts read the header first
  ASSERT_EQ(head.size(), 9u);
  EXPECT_EQ(u16(head, 2), 9u + 9u + 7u + 7u);
  const Bytes c = get_descriptor(2, 0, 255).data;
  ASSERT_EQ(c.size(), u16(head, 2));
  EXPECT_EQ(c[1], 2);
  EXPECT_EQ(c[4], 1);      // bNumInterfaces
  EXPECT_EQ(c[5], 1);      // bConfigurationValue
  EXPECT_EQ(c[7] & 0x80, 0x80);  // D7 reserved, one
  // Walk the descriptors by bLength: they tile wTotalLength exactly.
  std::vector<std::pair<uint8_t, size_t>> seen;  // (type, offset)
  for (size_t at = 0; at < c.size(); at += c[at]) {
    ASSERT_GE(c[at], 2);
    seen.push_back({c[at + 1], at});
  }
  ASSERT_EQ(seen.size(), 4u);
  const size_t i = seen[1].second;
  EXPECT_EQ(seen[1].first, 4);  // INTERFACE
  EXPECT_EQ(c[i + 4], 2);       // bNumEndpoints
  EXPECT_EQ(c[i + 5], 0xFF);    // vendor specific
  const uint8_t addresses[2] = {0x01, 0x81};
  for (int k = 0; k < 2; ++k) {
    const size_t e = seen[static_cast<size_t>(2 + k)].second;
    EXPECT_EQ(seen[static_cast<size_t>(2 + k)].first, 5);  // ENDPOINT
    EXPECT_EQ(c[e], 7);
    EXPECT_EQ(c[e + 2], addresses[k]);
    EXPECT_EQ(c[e + 3], 0x02);       // bulk
    EXPECT_EQ(u16(c, e + 4), 64u);   // full-speed bulk maximum
  }
}

TEST(UsbDescriptors, StringsAreUtf16leWithTheGloveIdAsSerial) {
  EXPECT_EQ(get_descriptor(3, 0, 255).data, (Bytes{4, 3, 0x09, 0x04}));
  const Bytes serial = get_descriptor(3, 3, 255, 0x0409).data;
  Bytes expect = {static_cast<uint8_t>(2 + 2 * std::strlen(kSerial)), 3};
  const Bytes text = utf16le(kSerial);
  expect.insert(expect.end(), text.begin(), text.end());
  EXPECT_EQ(serial, expect);
  const Bytes manufacturer = get_descriptor(3, 1, 255, 0x0409).data;
  EXPECT_EQ(Bytes(manufacturer.begin() + 2, manufacturer.end()), utf16le("fiberhand"));
  EXPECT_EQ(manufacturer[0], manufacturer.size());
  const Bytes product = get_descriptor(3, 2, 255, 0x0409).data;
  EXPECT_EQ(Bytes(product.begin() + 2, product.end()), utf16le("fiberhand glove link"));
  EXPECT_TRUE(get_descriptor(3, 4, 255, 0x0409).stall);   // no such string
  EXPECT_TRUE(get_descriptor(3, 3, 255, 0x0407).stall);   // a language it does not have
  // A serial that is not 1..32 printable ASCII bytes is never sent.
  for (const char* bad : {"", "FH\x01", "0123456789abcdef0123456789abcdef0"})
    EXPECT_TRUE(request(0x80, 6, 0x0303, 0x0409, 255, configured(), identity(bad)).stall) << bad;
}

TEST(UsbDescriptors, BosCarriesTheMsOs20PlatformCapability) {
  const Bytes head = get_descriptor(0x0F, 0, 5).data;
  ASSERT_EQ(head.size(), 5u);
  EXPECT_EQ(head[0], 5);
  EXPECT_EQ(head[1], 0x0F);
  EXPECT_EQ(u16(head, 2), 5u + 7u + 28u);  // header, USB 2.0 Extension, platform
  EXPECT_EQ(head[4], 2);
  const Bytes b = get_descriptor(0x0F, 0, 255).data;
  ASSERT_EQ(b.size(), u16(head, 2));
  // USB 2.0 Extension: bLength 7, DEVICE CAPABILITY, type 2, no LPM.
  EXPECT_EQ(Bytes(b.begin() + 5, b.begin() + 12), (Bytes{7, 0x10, 0x02, 0, 0, 0, 0}));
  const size_t p = 12;
  EXPECT_EQ(b[p], 28);
  EXPECT_EQ(b[p + 1], 0x10);
  EXPECT_EQ(b[p + 2], 0x05);  // PLATFORM
  EXPECT_EQ(b[p + 3], 0);
  EXPECT_EQ(Bytes(b.begin() + p + 4, b.begin() + p + 20),
            guid_bytes("D8DD60DF-4589-4CC7-9CD2-659D9E648A9F"));
  EXPECT_EQ(u32(b, p + 20), 0x06030000ul);  // Windows 8.1
  EXPECT_EQ(u16(b, p + 24), fh::usb_ms_os_descriptor_set().size);
  EXPECT_EQ(b[p + 26], fh::kMsOsVendorCode);
  EXPECT_EQ(b[p + 27], 0);  // no alternate enumeration
}

TEST(UsbDescriptors, MsOs20SetBindsWinUsbWithTheInterfaceGuid) {
  const Reply r = request(0xC0, fh::kMsOsVendorCode, 0, 0x07, 0xFFFF);
  ASSERT_FALSE(r.stall);
  const Bytes& s = r.data;
  const std::string name = "DeviceInterfaceGUIDs";
  const std::string guid = fh::kUsbInterfaceGuid;
  // Header 10 + compatible ID 20 + registry property (8 + name + 2 + data).
  const size_t property = 8 + 2 * (name.size() + 1) + 2 + 2 * (guid.size() + 2);
  EXPECT_EQ(property, 132u);
  ASSERT_EQ(s.size(), 10u + 20u + property);
  EXPECT_EQ(u16(s, 0), 10u);     // set header wLength
  EXPECT_EQ(u16(s, 2), 0x00u);   // MS_OS_20_SET_HEADER_DESCRIPTOR
  EXPECT_EQ(u32(s, 4), 0x06030000ul);
  EXPECT_EQ(u16(s, 8), s.size());  // wTotalLength
  EXPECT_EQ(u16(s, 10), 20u);
  EXPECT_EQ(u16(s, 12), 0x03u);  // MS_OS_20_FEATURE_COMPATBLE_ID
  EXPECT_EQ(Bytes(s.begin() + 14, s.begin() + 30),
            (Bytes{'W', 'I', 'N', 'U', 'S', 'B', 0, 0, 0, 0, 0, 0, 0, 0, 0, 0}));
  const size_t q = 30;
  EXPECT_EQ(u16(s, q), property);
  EXPECT_EQ(u16(s, q + 2), 0x04u);  // MS_OS_20_FEATURE_REG_PROPERTY
  EXPECT_EQ(u16(s, q + 4), 0x07u);  // REG_MULTI_SZ
  EXPECT_EQ(u16(s, q + 6), 42u);
  Bytes want_name = utf16le(name);
  want_name.insert(want_name.end(), {0, 0});
  EXPECT_EQ(Bytes(s.begin() + q + 8, s.begin() + q + 50), want_name);
  EXPECT_EQ(u16(s, q + 50), 80u);
  Bytes want_data = utf16le(guid);
  want_data.insert(want_data.end(), {0, 0, 0, 0});
  EXPECT_EQ(Bytes(s.begin() + q + 52, s.end()), want_data);
  EXPECT_EQ(guid.size(), 38u);  // {8-4-4-4-12}
  // Truncated to wLength, like every IN request; other indexes and codes stall.
  EXPECT_EQ(request(0xC0, fh::kMsOsVendorCode, 0, 0x07, 10).data, Bytes(s.begin(), s.begin() + 10));
  EXPECT_TRUE(request(0xC0, fh::kMsOsVendorCode, 0, 0x08, 64).stall);  // alternate enumeration
  EXPECT_TRUE(request(0xC0, fh::kMsOsVendorCode + 1, 0, 0x07, 64).stall);
  EXPECT_TRUE(request(0x40, fh::kMsOsVendorCode, 0, 0x07, 0).stall);   // host-to-device
}

TEST(UsbControl, EnumerationStatesAndRefusals) {
  fh::UsbState fresh;
  Reply r = request(0x00, 0x05, 9, 0, 0, fresh);  // SET_ADDRESS 9
  ASSERT_FALSE(r.stall);
  EXPECT_TRUE(r.data.empty());
  EXPECT_EQ(r.next.address, 9);
  EXPECT_TRUE(request(0x00, 0x09, 1, 0, 0, fresh).stall);  // not addressed yet
  r = request(0x00, 0x09, 1, 0, 0, r.next);                // SET_CONFIGURATION 1
  ASSERT_FALSE(r.stall);
  EXPECT_EQ(r.next.configuration, 1);
  EXPECT_EQ(request(0x80, 0x08, 0, 0, 1, r.next).data, Bytes{1});  // GET_CONFIGURATION
  EXPECT_EQ(request(0x80, 0x00, 0, 0, 2, r.next).data, (Bytes{0, 0}));  // GET_STATUS
  EXPECT_TRUE(request(0x00, 0x09, 2, 0, 0, r.next).stall);  // no configuration 2
  EXPECT_TRUE(request(0x00, 0x05, 3, 0, 0, r.next).stall);  // SET_ADDRESS when configured
  EXPECT_TRUE(request(0x00, 0x05, 128, 0, 0, fresh).stall);  // addresses are 7 bits
  EXPECT_EQ(request(0x00, 0x09, 0, 0, 0, r.next).next.configuration, 0);  // deconfigure
  EXPECT_TRUE(get_descriptor(6, 0, 10).stall);   // DEVICE_QUALIFIER: full speed only
  EXPECT_TRUE(get_descriptor(2, 1, 9).stall);    // one configuration
  EXPECT_TRUE(get_descriptor(7, 0, 9).stall);    // OTHER_SPEED_CONFIGURATION
  EXPECT_TRUE(request(0x81, 0x06, 0x2200, 0, 64).stall);  // interface (HID report)
  EXPECT_TRUE(request(0x21, 0x20, 0, 0, 7).stall);        // class request (CDC line coding)
  EXPECT_TRUE(request(0x80, 0x0C, 0, 0, 2).stall);        // unknown standard request
  // A short output buffer stalls instead of writing past it.
  const uint8_t raw[8] = {0x80, 6, 0, 1, 0, 0, 18, 0};
  uint8_t small[16];
  EXPECT_EQ(fh::usb_handle_setup(identity(), configured(), fh::parse_setup(raw), small,
                                 sizeof small).status,
            fh::UsbControlStatus::kStall);
}

TEST(UsbControl, EveryRequestWithoutAllocationAndWithinWLength) {
  const unsigned long before = fh::test::g_allocations;
  uint8_t out[fh::kUsbMaxControlBytes];
  size_t replies = 0;
  for (unsigned type : {0x00u, 0x80u, 0xC0u, 0x40u, 0x81u}) {
    for (unsigned req = 0; req < 40; ++req) {
      for (unsigned value : {0x0000u, 0x0100u, 0x0200u, 0x0300u, 0x0301u, 0x0302u, 0x0303u,
                             0x0F00u, 0x0001u}) {
        for (unsigned length : {0u, 1u, 8u, 64u, 0xFFFFu}) {
          const uint8_t raw[8] = {static_cast<uint8_t>(type), static_cast<uint8_t>(req),
                                  static_cast<uint8_t>(value & 0xFF),
                                  static_cast<uint8_t>(value >> 8), 0x09, 0x04,
                                  static_cast<uint8_t>(length & 0xFF),
                                  static_cast<uint8_t>(length >> 8)};
          const fh::UsbControlResult r = fh::usb_handle_setup(
              identity(), configured(), fh::parse_setup(raw), out, sizeof out);
          ASSERT_LE(r.length, length);
          replies += r.status == fh::UsbControlStatus::kData;
        }
      }
    }
  }
  EXPECT_EQ(fh::test::g_allocations, before);
  EXPECT_GT(replies, 0u);
}

}  // namespace
