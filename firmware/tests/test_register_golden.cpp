// Fidelity of the fixed-point registration against the float reference on the
// same inputs (golden vectors from tools/goldens/make_registration_goldens.py:
// simulated reconstructions rounded to Q15.16, and the reference's answers).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "registration/register.hpp"
#include "tests/float_policies.hpp"
#include "tests/golden_io.hpp"

namespace {

using fh::test::get;
using fh::test::read_golden;

TEST(RegisterGolden, AgreesWithTheFloatReference) {
  const char* const names[] = {"thumb", "index", "middle", "ring", "pinky"};
  std::vector<uint8_t> table_bytes[5];
  fh::TunnelTableView tables[5];
  for (int d = 0; d < 5; ++d) {
    table_bytes[d] = read_golden(std::string("tables/") + names[d] + ".fhtt");
    ASSERT_EQ(fh::parse_tunnel_table(table_bytes[d].data(), table_bytes[d].size(), &tables[d]),
              fh::TableStatus::kOk);
  }
  const std::vector<uint8_t> blob = read_golden("registration.bin");
  ASSERT_GE(blob.size(), 8U);
  ASSERT_EQ(std::memcmp(blob.data(), "FHGR", 4), 0);
  const uint8_t* p = blob.data() + 4;
  ASSERT_EQ(get<uint16_t>(p), 1);
  const int n_records = get<uint16_t>(p);
  auto ws = std::make_unique<fh::RegisterWorkspace>();
  int agree = 0, both_ok = 0, status_mismatch = 0;
  double worst_mm = 0.0;
  // The same algorithm source over a double policy (float_policies.hpp): its
  // agreement with the reference is the algorithm's; the misfit curves of the
  // fixed and double runs show what fixed point costs where placements tie.
  using D = fh::test::FloatRegister<double>;
  static D::Workspace dws;
  int double_agree = 0, fixed_double_agree = 0;
  double misfit_rel_worst = 0.0;
  for (int k = 0; k < n_records; ++k) {
    const int digit = get<uint8_t>(p);
    const bool ref_ok = get<uint8_t>(p) != 0;
    const int n = get<uint16_t>(p);
    const int ref_start = get<int32_t>(p);
    double r[9], t[3];
    for (double& v : r) v = get<double>(p);
    for (double& v : t) v = get<double>(p);
    (void)get<double>(p);  // ssr
    std::vector<fh::Vec3P> pts(static_cast<size_t>(n));
    for (auto& q : pts) {
      q.x.raw = get<int32_t>(p);
      q.y.raw = get<int32_t>(p);
      q.z.raw = get<int32_t>(p);
    }
    const fh::Registration got = fh::register_fiber(pts.data(), n, tables[digit], -1, -1, ws.get());
    const bool ok = got.status == fh::RegisterStatus::kOk;
    std::vector<D::Point> dpts(static_cast<size_t>(n));
    for (size_t i = 0; i < dpts.size(); ++i) {
      dpts[i] = {std::ldexp(pts[i].x.raw, -16), std::ldexp(pts[i].y.raw, -16),
                 std::ldexp(pts[i].z.raw, -16)};
    }
    const auto dr = fh::register_fiber_t(D{}, dpts.data(), n, tables[digit], -1, -1, &dws);
    double_agree += (dr.status == fh::RegisterStatus::kOk) == ref_ok &&
                            (!ref_ok || dr.start_index == ref_start) ? 1 : 0;
    fixed_double_agree += dr.start_index == got.start_index ? 1 : 0;
    if (ok && dr.status == fh::RegisterStatus::kOk) {
      for (int j = got.lo; j <= got.hi; ++j) {  // fixed misfit: curvatures at 2^-26 /mm
        const double fixed = std::ldexp(static_cast<double>(ws->cost[j]), -52);
        misfit_rel_worst = std::fmax(misfit_rel_worst, std::fabs(fixed - dws.cost[j]) / dws.cost[j]);
      }
    }
    if (ok != ref_ok) {
      ++status_mismatch;
      continue;
    }
    if (!ok) continue;
    ++both_ok;
    if (got.start_index != ref_start) continue;
    ++agree;
    std::vector<fh::Vec3P> hub(static_cast<size_t>(n));
    fh::apply_transform(got.transform, pts.data(), n, hub.data());
    for (int i = 0; i < n; ++i) {
      const fh::Vec3P& q = pts[static_cast<size_t>(i)];
      const double x[3] = {q.x.raw / 65536.0, q.y.raw / 65536.0, q.z.raw / 65536.0};
      const fh::Vec3P& h = hub[static_cast<size_t>(i)];
      const double mine[3] = {h.x.raw / 65536.0, h.y.raw / 65536.0, h.z.raw / 65536.0};
      for (int a = 0; a < 3; ++a) {
        const double want = r[3 * a] * x[0] + r[3 * a + 1] * x[1] + r[3 * a + 2] * x[2] + t[a];
        worst_mm = std::fmax(worst_mm, std::fabs(mine[a] - want));
      }
    }
  }
  ASSERT_EQ(static_cast<size_t>(p - blob.data()), blob.size());
  const double agreement = both_ok ? static_cast<double>(agree) / both_ok : 0.0;
  RecordProperty("records", n_records);
  RecordProperty("start_index_agreement", std::to_string(agreement));
  RecordProperty("fiber_max_diff_mm_when_agreeing", std::to_string(worst_mm));
  RecordProperty("status_mismatches", status_mismatch);
  EXPECT_EQ(status_mismatch, 0);
  EXPECT_GE(agreement, 0.99);
  EXPECT_LE(worst_mm, 0.01);
  RecordProperty("double_policy_agreement", double_agree);
  RecordProperty("fixed_double_agreement", fixed_double_agree);
  RecordProperty("misfit_relative_error_max", std::to_string(misfit_rel_worst));
  std::printf("Registration policies over %d fibers: double agrees with the reference on %d, "
              "fixed with double on %d; misfit relative error of fixed point up to %.1e\n",
              n_records, double_agree, fixed_double_agree, misfit_rel_worst);
  EXPECT_EQ(double_agree, n_records);  // the algorithm is the reference's
  EXPECT_GE(fixed_double_agree, n_records - 3);
  EXPECT_LE(misfit_rel_worst, 1e-4);
}

}  // namespace
