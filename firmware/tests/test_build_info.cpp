// The firmware's identity strings (common/build_info.hpp): the version is
// CMake's project version, and the build id is git describe's output (an
// abbreviated commit, maybe after a tag and before "-dirty") or "unknown".
#include <gtest/gtest.h>

#include <cctype>
#include <cstring>
#include <string>

#include "common/build_info.hpp"

namespace {

TEST(BuildInfo, VersionIsTheProjectsAndTheBuildIdARevision) {
  EXPECT_STREQ(fh::kFirmwareVersion, FH_PROJECT_VERSION);
  const std::string id = fh::kBuildId;
  ASSERT_FALSE(id.empty());
  EXPECT_LE(id.size(), 47U);  // DeviceInfo.build_id's bound (device.options)
  if (id == "unknown") return;  // built outside a git checkout
  for (char c : id) EXPECT_TRUE(std::isgraph(static_cast<unsigned char>(c))) << id;
  // git describe --always: the commit's abbreviation, at least 7 hex digits.
  std::string core = id;
  const std::string dirty = "-dirty";
  if (core.size() > dirty.size() && core.compare(core.size() - dirty.size(), dirty.size(), dirty) == 0) {
    core.resize(core.size() - dirty.size());
  }
  const size_t g = core.rfind("-g");
  const std::string hash = g == std::string::npos ? core : core.substr(g + 2);
  EXPECT_GE(hash.size(), 7U) << id;
  for (char c : hash) EXPECT_TRUE(std::isxdigit(static_cast<unsigned char>(c))) << id;
}

}  // namespace
