// Which firmware this is: the project version (firmware/CMakeLists.txt's
// project(... VERSION ...), the one place it is written) and the source
// revision it was built from (`git describe --always --dirty` at build time,
// "unknown" outside a git checkout). Generated into the build tree by
// common/build_info.cmake, which rewrites the file only when the revision
// changes, so an unchanged tree rebuilds nothing. Identity strings only: no
// pipeline code reads them, so outputs do not depend on them.
#pragma once

namespace fh {

extern const char kFirmwareVersion[];
extern const char kBuildId[];

}  // namespace fh
