// fh_replay: the x86 firmware pipeline over a recorded session.
//
// The host (`fiberhand replay`, host/fiberhand/firmware/replay.py) reads the
// MCAP recording and writes its wavelength frames to stdin; fh_replay runs
// each through fh::Pipeline and writes one pose record per frame to stdout.
// Little-endian, layout version 1:
//
//   stdin:  "FHRP" u16 version; the hand shape (HandShapeQ field order, i32);
//           the hub placement (i32 R[9] Q1.30, i32 t[3] Q15.16); per digit
//           u32 length + a tunnel table (FHTT); then per frame i64 t_ns,
//           u8 present mask, i32 wavelengths[5][3][26] (pm x 2^8),
//           u8 valid[5][3][26], to end of file.
//   stdout: "FHPO" u16 version, u8 flags (bit 0: fibers); per frame i64 t_ns,
//           u8 solved, u8 converged, u8 iterations, u8 status[5], u8 detail[5],
//           i16 start_index[5], i32 digit_rms[5] (Q15.16 mm), i32 theta[28],
//           i32 landmarks[21][3], and with --fibers i32 fibers[5][251][3] (the
//           registered fibers in the hub frame, Q15.16 mm; 0 where none).
//
// A malformed header or a truncated frame ends the run with a message on
// stderr and exit code 2; the frames before it are written. --version and
// --help print and exit 0.
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>

#include "common/build_info.hpp"
#include "pipeline/pipeline.hpp"
#include "replay/fhrp.hpp"
#include "shape/reconstruct.hpp"

namespace {

using fh::fhrp::kMaxTableBytes;

constexpr const char* kUsage =
    "usage: fh_replay [--fibers] < FHRP stream > FHPO poses\n"
    "       fh_replay --version\n";

uint8_t g_tables[fh::kDigits][kMaxTableBytes];

bool read_exact(void* dst, size_t n) { return std::fread(dst, 1, n, stdin) == n; }

template <typename T>
void write_value(const T& v) {
  std::fwrite(&v, sizeof v, 1, stdout);
}

int fail(const char* what) {
  std::fprintf(stderr, "fh_replay: %s\n", what);
  return 2;
}

// 0: a frame read; 1: clean end of input; -1: truncated.
int read_frame(fh::WavelengthFrame* f) {
  static uint8_t raw[fh::fhrp::kFrameBytes];
  const size_t got = std::fread(raw, 1, sizeof raw, stdin);
  if (got == 0 && std::feof(stdin)) return 1;
  if (got != sizeof raw) return -1;
  fh::fhrp::decode_frame(raw, f);
  return 0;
}

void write_pose(const fh::PoseFrame& p) {
  auto put = [](const void* v, size_t n) { std::fwrite(v, n, 1, stdout); };
  fh::fhrp::write_pose(put, p);
}

// Static: the pipeline's workspaces are ~60 KB, as on the MCU (no big stack).
fh::IkModel g_model;
fh::WavelengthFrame g_frame;
fh::PoseFrame g_pose;

}  // namespace

int main(int argc, char** argv) {
  bool with_fibers = false;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--fibers") == 0) {
      with_fibers = true;
    } else if (std::strcmp(argv[i], "--version") == 0) {
      std::printf("fh_replay %s (%s)\n", fh::kFirmwareVersion, fh::kBuildId);
      return 0;
    } else if (std::strcmp(argv[i], "--help") == 0 || std::strcmp(argv[i], "-h") == 0) {
      std::fputs(kUsage, stdout);
      return 0;
    } else {
      std::fputs(kUsage, stderr);
      return 2;
    }
  }
  fh::HandShapeQ shape{};
  fh::HubPlacementQ placement{};
  fh::TunnelTableView tables[fh::kDigits];
  auto read = [](void* p, size_t n) { return read_exact(p, n); };
  const fh::fhrp::HeaderError bad =
      fh::fhrp::read_header(read, &shape, &placement, g_tables, tables);
  if (bad.table != fh::TableStatus::kOk) {
    std::fprintf(stderr, "fh_replay: tunnel table %d: %s\n", bad.digit, bad.what);
    return 2;
  }
  if (bad.what != nullptr) return fail(bad.what);
  fh::make_ik_model(shape, placement, &g_model);
  static fh::Pipeline pipeline(tables, g_model);
  auto put = [](const void* v, size_t n) { std::fwrite(v, n, 1, stdout); };
  fh::fhrp::write_pose_header(put, with_fibers);
  int64_t pipeline_ns = 0;  // time inside Pipeline::process only (no I/O)
  for (;;) {
    const int r = read_frame(&g_frame);
    if (r == 1) break;
    if (r < 0) {
      std::fflush(stdout);
      return fail("truncated frame");
    }
    const auto t0 = std::chrono::steady_clock::now();
    pipeline.process(g_frame, &g_pose);
    pipeline_ns += std::chrono::duration_cast<std::chrono::nanoseconds>(
                       std::chrono::steady_clock::now() - t0).count();
    write_pose(g_pose);
    if (with_fibers) {
      for (int d = 0; d < fh::kDigits; ++d) {
        const fh::Vec3P* f = pipeline.fiber(d);
        for (int i = 0; i < fh::gen::kShapePoints; ++i) {
          const fh::Vec3P p = f != nullptr ? f[i] : fh::Vec3P{};
          write_value(p.x.raw);
          write_value(p.y.raw);
          write_value(p.z.raw);
        }
      }
    }
  }
  const fh::PipelineCounters& c = pipeline.counters();
  std::fprintf(stderr,
               "fh_replay: %u frames, %u solved, %u not converged, %u digits missing, "
               "%u shape failures, %u registration failures, %u time steps backwards; "
               "pipeline %lld ns\n",
               c.frames, c.solved, c.not_converged, c.digits_missing, c.shape_failures,
               c.registration_failures, c.time_backwards, static_cast<long long>(pipeline_ns));
  return std::fflush(stdout) == 0 ? 0 : fail("writing the poses failed");
}
