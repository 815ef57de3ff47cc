// fh_mps2_bench: a recorded session through the pipeline on the emulated
// Cortex-M4, for the measurements of make bench (tools/bench/bench.py).
//
// Arguments (semihosting): --in FHRP --poses FHPO --stats FILE [--cold N]
//   FHRP   the session as fh_replay reads it (replay/replay_main.cpp's layout)
//   FHPO   the poses, byte for byte as fh_replay writes them (no --fibers), so
//          the output hashes compare across targets
//   FILE   per frame, little-endian u32: pass (0 tracked, 1 cold), instructions
//          of Pipeline::process, of its shape stage (5 x reconstruct_shape), of
//          its registration (5 x FiberTracker::update), of its IK (solve_ik),
//          and the IK's iterations
//   --cold N: afterwards, every (frames / N)-th frame again after
//          Pipeline::reset: each tracker searches its full range and the IK
//          starts cold (the worst case)
// Instructions are SysTick counts on the processor clock; run under QEMU
// -icount shift=0 (one instruction per ns), calibrated at start against a
// loop of known length. The stages are timed by re-running them on copies of
// the pipeline's state (its trackers, its previous pose), and the copies'
// results must equal the pipeline's (else exit 1), so the split is the
// pipeline's own. Also prints each entry point's stack (painting).
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <new>

#include "pipeline/pipeline.hpp"
#include "platform/mps2/board.hpp"
#include "registration/register.hpp"
#include "replay/fhrp.hpp"
#include "shape/reconstruct.hpp"

namespace {

using fh::mps2::print;
using fh::mps2::print_uint;

using fh::fhrp::kMaxTableBytes;

int g_in = -1;
int g_poses = -1;
uint8_t g_tables[fh::kDigits][kMaxTableBytes];

constexpr size_t kMaxFrames = 4096;
using fh::fhrp::kFrameBytes;
uint8_t g_raw[kFrameBytes];

// 0: a frame; 1: end of input; -1: truncated.
int read_frame(fh::WavelengthFrame* f) {
  const size_t got = fh::mps2::sh_read_some(g_in, g_raw, kFrameBytes);
  if (got == 0) return 1;
  if (got != kFrameBytes && !fh::mps2::sh_read(g_in, g_raw + got, kFrameBytes - got)) return -1;
  fh::fhrp::decode_frame(g_raw, f);
  return 0;
}

// fh_replay's pose record (fhrp::write_pose), one semihosting write per pose.
uint8_t g_record[512];
size_t g_at = 0;

bool write_pose(const fh::PoseFrame& p) {
  g_at = 0;
  auto put = [](const void* v, size_t n) {
    std::memcpy(g_record + g_at, v, n);
    g_at += n;
  };
  fh::fhrp::write_pose(put, p);
  return fh::mps2::sh_write(g_poses, g_record, g_at);
}

// --- instruction counts
uint64_t g_calibration_ticks = 0;
constexpr uint32_t kCalibrationLoops = 1'000'000;  // 2 instructions each

void calibrate() {
  const uint64_t t0 = fh::mps2::counter_now();
  uint32_t n = kCalibrationLoops;
  __asm__ volatile("1: subs %0, %0, #1\n bne 1b" : "+r"(n) : : "cc");
  g_calibration_ticks = fh::mps2::counter_now() - t0;
}

// Ticks -> instructions by the calibration loop (2 x kCalibrationLoops).
uint32_t instructions(uint64_t ticks) {
  if (g_calibration_ticks == 0) return 0;
  return static_cast<uint32_t>(ticks * (2ULL * kCalibrationLoops) / g_calibration_ticks);
}

fh::IkModel g_model;
fh::WavelengthFrame g_frame;
fh::PoseFrame g_pose;
fh::ShapeWorkspace g_shape_ws;
fh::RegisterWorkspace g_register_ws;
fh::IkWorkspace g_ik_ws;
fh::Vec3P g_fine[fh::gen::kShapePoints];
fh::IkResult g_result;
fh::TunnelTableView g_views[fh::kDigits];
alignas(fh::Pipeline) unsigned char g_pipeline_storage[sizeof(fh::Pipeline)];

struct Previous {
  int32_t theta[fh::kParameters];
  bool has = false;
  int64_t t_ns = 0;
};

struct Stats {
  uint32_t pass, total, shape, registration, ik, iterations;
};

int g_stats = -1;
size_t g_stack_process = 0;
bool g_mismatch = false;

// One frame: the pipeline timed whole, then its stages re-run on copies of its
// state before the frame (trackers, previous pose) and timed one by one.
bool run_frame(fh::Pipeline* pipeline, Previous* prev, uint32_t pass) {
  fh::FiberTracker trackers[fh::kDigits] = {pipeline->tracker(0), pipeline->tracker(1),
                                             pipeline->tracker(2), pipeline->tracker(3),
                                             pipeline->tracker(4)};
  fh::mps2::stack_repaint();
  const size_t depth = fh::mps2::stack_depth();
  const uint64_t t0 = fh::mps2::counter_now();
  pipeline->process(g_frame, &g_pose);
  const uint64_t t1 = fh::mps2::counter_now();
  const size_t used = fh::mps2::stack_high_water() - depth;
  if (used > g_stack_process) g_stack_process = used;

  Stats s{pass, instructions(t1 - t0), 0, 0, 0, g_pose.iterations};
  for (int d = 0; d < fh::kDigits; ++d) {
    if (g_pose.status[d] != fh::DigitStatus::kOk && g_pose.status[d] != fh::DigitStatus::kNotConverged &&
        g_pose.status[d] != fh::DigitStatus::kRegistrationFailed) {
      continue;  // the pipeline stopped before registration (or before the shape)
    }
    const uint64_t a = fh::mps2::counter_now();
    const fh::ShapeStatus st = fh::reconstruct_shape(g_frame.wavelengths[d], g_frame.valid[d], g_fine,
                                                     &g_shape_ws, fh::kCurvatureFracBits);
    const uint64_t b = fh::mps2::counter_now();
    const fh::Registration reg = trackers[d].update(g_fine, fh::gen::kShapePoints, g_frame.t_ns,
                                                    &g_register_ws, fh::kCurvatureFracBits);
    const uint64_t c = fh::mps2::counter_now();
    s.shape += instructions(b - a);
    s.registration += instructions(c - b);
    if (st != fh::ShapeStatus::kOk) g_mismatch = true;
    if (reg.status == fh::RegisterStatus::kOk && reg.start_index != g_pose.start_index[d]) g_mismatch = true;
  }
  fh::IkFibers fibers;
  fibers.n = fh::gen::kShapePoints;
  for (int d = 0; d < fh::kDigits; ++d) fibers.points[d] = pipeline->fiber(d);
  const int64_t gap = g_frame.t_ns - prev->t_ns;
  const bool tie = prev->has && gap >= 0 && gap <= fh::kPreviousMaxGapNs;
  const uint64_t a = fh::mps2::counter_now();
  fh::solve_ik(g_model, fibers, prev->has ? prev->theta : g_model.cold_start, tie ? prev->theta : nullptr,
               &g_ik_ws, &g_result);
  s.ik = instructions(fh::mps2::counter_now() - a);
  if (std::memcmp(g_result.theta, g_pose.theta, sizeof g_pose.theta) != 0) g_mismatch = true;
  if (g_result.solved) {
    std::memcpy(prev->theta, g_result.theta, sizeof prev->theta);
    prev->has = true;
    prev->t_ns = g_frame.t_ns;
  }
  return fh::mps2::sh_write(g_stats, &s, sizeof s);
}

char g_args[1024];

int fail(const char* what) {
  print("fh_mps2_bench: ");
  print(what);
  print("\n");
  return 2;
}

}  // namespace

int fh::mps2::app_main() {
  const char* argv[12] = {};
  const int argc = sh_arguments(g_args, sizeof g_args, argv, 12);
  const char* in = nullptr;
  const char* poses = nullptr;
  const char* stats = nullptr;
  uint32_t cold = 0;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::strcmp(argv[i], "--in") == 0) {
      in = argv[i + 1];
    } else if (std::strcmp(argv[i], "--poses") == 0) {
      poses = argv[i + 1];
    } else if (std::strcmp(argv[i], "--stats") == 0) {
      stats = argv[i + 1];
    } else if (std::strcmp(argv[i], "--cold") == 0) {
      cold = 0;
      for (const char* c = argv[i + 1]; *c >= '0' && *c <= '9' && cold < 100000; ++c) {
        cold = cold * 10 + static_cast<uint32_t>(*c - '0');
      }
    }
  }
  if (in == nullptr || poses == nullptr || stats == nullptr || argc % 2 == 0) {
    return fail("usage: fh_mps2_bench --in FHRP --poses FHPO --stats FILE [--cold N]");
  }
  g_in = sh_open(in, kReadBinary);
  g_poses = sh_open(poses, kWriteBinary);
  g_stats = sh_open(stats, kWriteBinary);
  if (g_in < 0 || g_poses < 0 || g_stats < 0) return fail("cannot open the files");
  fh::HandShapeQ shape{};
  fh::HubPlacementQ placement{};
  auto read = [](void* p, size_t n) { return fh::mps2::sh_read(g_in, p, n); };
  const fh::fhrp::HeaderError bad =
      fh::fhrp::read_header(read, &shape, &placement, g_tables, g_views);
  if (bad.what != nullptr) return fail(bad.what);
  fh::make_ik_model(shape, placement, &g_model);
  fh::Pipeline* pipeline = new (g_pipeline_storage) fh::Pipeline(g_views, g_model);
  bool written = true;
  auto put = [&written](const void* v, size_t n) { written = written && sh_write(g_poses, v, n); };
  fh::fhrp::write_pose_header(put, false);
  if (!written) return fail("writing the poses failed");

  counter_start();
  calibrate();
  Previous prev;
  uint32_t frames = 0;
  for (; frames < kMaxFrames; ++frames) {
    const int r = read_frame(&g_frame);
    if (r == 1) break;
    if (r < 0) return fail("truncated frame");
    if (!run_frame(pipeline, &prev, 0) || !write_pose(g_pose)) return fail("writing failed");
  }
  // The worst case: frames again from a reset pipeline (full-range search, cold IK).
  const long length = sh_length(g_in);
  const size_t body = static_cast<size_t>(frames) * kFrameBytes;
  if (length < 0 || static_cast<size_t>(length) < body) return fail("cannot size the input");
  const size_t header = static_cast<size_t>(length) - body;
  const uint32_t step = cold > 0 && frames > cold ? frames / cold : 1;
  for (uint32_t k = 0; cold > 0 && k < frames; k += step) {
    if (!sh_seek(g_in, header + k * kFrameBytes) || read_frame(&g_frame) != 0) {
      return fail("cannot read a frame again");
    }
    pipeline->reset();
    prev = Previous{};
    if (!run_frame(pipeline, &prev, 1)) return fail("writing failed");
  }
  print("calibration ticks ");
  print_uint(g_calibration_ticks);
  print(" for ");
  print_uint(2ULL * kCalibrationLoops);
  print(" instructions\nframes ");
  print_uint(frames);
  print("\nstack Pipeline::process ");
  print_uint(g_stack_process);
  print(" bytes\nsizeof Pipeline ");
  print_uint(sizeof(fh::Pipeline));
  print(" IkModel ");
  print_uint(sizeof(fh::IkModel));
  print("\n");
  if (g_mismatch) return fail("a stage re-run differs from the pipeline's own result");
  return 0;
}
