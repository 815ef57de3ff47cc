// The frame pipeline on real frames (shape.bin's wavelengths, the built-in
// glove's tables, ik.bin's hand and placement) and on the inputs it must
// survive: a digit absent, an all-zero fiber, sentinel readings, time going
// backwards, a long gap, no fiber at all. Every frame gives a pose and a
// status per digit; nothing allocates.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "pipeline/pipeline.hpp"
#include "tests/golden_io.hpp"
#include "tests/no_heap.hpp"

namespace {

using fh::DigitStatus;
using fh::test::get;
using fh::test::read_golden;

constexpr const char* kTableFiles[fh::kDigits] = {"thumb", "index", "middle", "ring", "pinky"};
constexpr int64_t kFrameNs = 16'666'667;

class PipelineTest : public ::testing::Test {
 protected:
  void SetUp() override {
    for (int d = 0; d < fh::kDigits; ++d) {
      table_bytes_[d] = read_golden(std::string("tables/") + kTableFiles[d] + ".fhtt");
      ASSERT_EQ(fh::parse_tunnel_table(table_bytes_[d].data(), table_bytes_[d].size(), &tables_[d]),
                fh::TableStatus::kOk);
    }
    ik_blob_ = read_golden("ik.bin");
    const fh::test::IkGoldenFile ik = fh::test::parse_ik_golden(ik_blob_);
    ASSERT_GT(ik.records, 0);
    fh::make_ik_model(ik.header.shape, ik.header.placement, &model_);
    // shape.bin: per glove frame, one record per digit in order.
    const std::vector<uint8_t> blob = read_golden("shape.bin");
    const uint8_t* q = blob.data() + 4;
    ASSERT_EQ(get<uint16_t>(q), 1);
    const int n = get<uint16_t>(q);
    for (int r = 0; r + fh::kDigits <= n && frames_.size() < 40; r += fh::kDigits) {
      fh::WavelengthFrame f;
      f.t_ns = static_cast<int64_t>(frames_.size()) * kFrameNs;
      f.present = 0x1F;
      for (int d = 0; d < fh::kDigits; ++d) {
        EXPECT_EQ(get<uint8_t>(q), d);
        for (auto& core : f.wavelengths[d]) {
          for (int32_t& v : core) v = get<int32_t>(q);
        }
        for (auto& core : f.valid[d]) {
          for (bool& v : core) v = get<uint8_t>(q) != 0;
        }
        q += 8 * 26 * 3 + 26;  // the reference's curvature: not needed here
      }
      frames_.push_back(f);
    }
    ASSERT_GE(frames_.size(), 20U);
    pipeline_.emplace(tables_, model_);
  }

  std::vector<uint8_t> table_bytes_[fh::kDigits];
  std::vector<uint8_t> ik_blob_;
  fh::TunnelTableView tables_[fh::kDigits];
  fh::IkModel model_;
  std::vector<fh::WavelengthFrame> frames_;
  std::optional<fh::Pipeline> pipeline_;  // holds references to tables_ and model_
};

// The landmarks are the FK of the returned theta.
void expect_consistent(const fh::IkModel& model, const fh::PoseFrame& pose) {
  static fh::HandPoseQ fk;
  fh::forward(model.shape, pose.theta, &fk);
  for (int l = 0; l < fh::kLandmarks; ++l) {
    EXPECT_EQ(fk.landmarks[l].x.raw, pose.landmarks[l].x.raw);
    EXPECT_EQ(fk.landmarks[l].z.raw, pose.landmarks[l].z.raw);
  }
}

TEST_F(PipelineTest, RealFramesRegisterEveryDigitAndSolve) {
  fh::Pipeline& pipeline = *pipeline_;
  fh::PoseFrame pose;
  int ok = 0;
  const unsigned long before = fh::test::g_allocations;
  for (const fh::WavelengthFrame& f : frames_) {
    pipeline.process(f, &pose);
    ASSERT_TRUE(pose.solved);
    for (int d = 0; d < fh::kDigits; ++d) {
      EXPECT_TRUE(pose.status[d] == DigitStatus::kOk || pose.status[d] == DigitStatus::kNotConverged);
      EXPECT_GE(pose.start_index[d], tables_[d].search_lo);
      EXPECT_LE(pose.start_index[d], tables_[d].search_hi);
      EXPECT_LT(pose.digit_rms[d].raw, 20 * 65536);  // within 20 mm of its fiber
    }
    ok += pose.converged ? 1 : 0;
  }
  EXPECT_EQ(fh::test::g_allocations, before);
  EXPECT_GE(ok, static_cast<int>(frames_.size()) - 2);  // warm frames converge
  expect_consistent(model_, pose);
  EXPECT_EQ(pipeline.counters().frames, frames_.size());
  EXPECT_EQ(pipeline.tracker(2).counters().full_searches, 1U);  // then windowed
}

TEST_F(PipelineTest, AbsentAllZeroAndSentinelFibersGetAStatusNotGarbage) {
  fh::Pipeline& pipeline = *pipeline_;
  fh::PoseFrame pose;
  for (int i = 0; i < 10; ++i) pipeline.process(frames_[static_cast<size_t>(i)], &pose);
  const fh::PoseFrame before = pose;

  fh::WavelengthFrame f = frames_[10];
  f.present &= static_cast<uint8_t>(~(1U << 1));  // index absent
  for (auto& core : f.wavelengths[2]) {           // middle: all zero, flagged valid
    for (int32_t& v : core) v = 0;
  }
  f.wavelengths[3][0][5] = std::numeric_limits<int32_t>::min();  // ring: two sentinels
  f.wavelengths[3][1][12] = std::numeric_limits<int32_t>::max();
  pipeline.process(f, &pose);
  EXPECT_EQ(pose.status[1], DigitStatus::kFiberMissing);
  EXPECT_EQ(pose.status[2], DigitStatus::kFiberMissing);
  EXPECT_TRUE(pose.status[3] == DigitStatus::kOk || pose.status[3] == DigitStatus::kNotConverged);
  EXPECT_TRUE(pose.solved);
  for (int d : {1, 2}) {  // joints of the missing digits held at the previous pose
    EXPECT_EQ(pose.start_index[d], -1);
    for (int k = 0; k < 4; ++k) {
      const int q = fh::kDigitParameterStart + 4 * d + k;
      EXPECT_EQ(pose.theta[q], before.theta[q]);
    }
  }
  expect_consistent(model_, pose);
}

TEST_F(PipelineTest, NoFiberKeepsThePreviousPose) {
  fh::Pipeline& pipeline = *pipeline_;
  fh::PoseFrame pose;
  fh::WavelengthFrame empty = frames_[0];
  empty.present = 0;
  pipeline.process(empty, &pose);  // cold and empty: the cold-start pose
  EXPECT_FALSE(pose.solved);
  for (int p = 0; p < fh::kParameters; ++p) EXPECT_EQ(pose.theta[p], model_.cold_start[p]);
  for (int i = 0; i < 5; ++i) pipeline.process(frames_[static_cast<size_t>(i)], &pose);
  const fh::PoseFrame last = pose;
  empty.t_ns = frames_[5].t_ns;
  pipeline.process(empty, &pose);
  EXPECT_FALSE(pose.solved);
  for (DigitStatus s : pose.status) EXPECT_EQ(s, DigitStatus::kFiberMissing);
  for (int p = 0; p < fh::kParameters; ++p) EXPECT_EQ(pose.theta[p], last.theta[p]);
  expect_consistent(model_, pose);
}

TEST_F(PipelineTest, TimeBackwardsAndLongGapsResetTheTrackers) {
  fh::Pipeline& pipeline = *pipeline_;
  fh::PoseFrame pose;
  for (int i = 0; i < 5; ++i) pipeline.process(frames_[static_cast<size_t>(i)], &pose);
  fh::WavelengthFrame back = frames_[5];
  back.t_ns = frames_[2].t_ns;  // time goes backwards
  pipeline.process(back, &pose);
  EXPECT_TRUE(pose.solved);
  EXPECT_EQ(pipeline.counters().time_backwards, 1U);
  EXPECT_EQ(pipeline.tracker(0).counters().resets_time_backwards, 1U);
  fh::WavelengthFrame later = frames_[6];
  later.t_ns = back.t_ns + int64_t{3600} * 1'000'000'000;  // an hour later
  pipeline.process(later, &pose);
  EXPECT_TRUE(pose.solved);
  EXPECT_EQ(pipeline.tracker(0).counters().resets_gap, 1U);
  EXPECT_EQ(pipeline.tracker(0).counters().full_searches, 3U);
  for (DigitStatus s : pose.status) {
    EXPECT_TRUE(s == DigitStatus::kOk || s == DigitStatus::kNotConverged) << fh::to_string(s);
  }
  expect_consistent(model_, pose);
}

}  // namespace
