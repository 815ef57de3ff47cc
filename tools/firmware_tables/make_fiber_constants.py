"""The fiber and hand-model constants the firmware compiles in, from the glove description.

    build/venv/bin/python tools/firmware_tables/make_fiber_constants.py [--out FILE]

Writes ``firmware/generated/fiber_constants.hpp``: the nominal Bragg
wavelengths (pm x 256) and, per grating, the 3x3 solve from wavelength
shifts to [common-mode strain, k1, k2] (the reference's
`curvature_lsq_matrix` divided by gauge factor x nominal wavelength;
per pm, LSB 2^-46), the not-a-knot spline from the gratings to the 1 mm
samples factored for an O(n) evaluation (`_spline`: the constant tridiagonal
solve for the second derivatives as a Thomas sweep, then four coefficients per
sample; together they are the reference's `interpolation_matrix`), and the hand
model's joint limits in theta's raw formats (INT32_MIN / INT32_MAX where a
parameter is unlimited). A host test
regenerates it and fails on a difference.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from fiberhand.glove import FiberSpec, load_glove
from fiberhand.handmodel import LOWER_LIMITS, PARAMETERS, UPPER_LIMITS
from fiberhand.shape.curvature import curvature_lsq_matrix, interpolation_matrix

REPO = Path(__file__).resolve().parents[2]
DEFAULT_OUT = REPO / "firmware" / "generated" / "fiber_constants.hpp"
WAVELENGTH_FRAC_BITS = 8
SOLVE_FRAC_BITS = 46


def _ints(values: np.ndarray, name: str) -> list[int]:
    out = [int(v) for v in np.round(values).astype(np.int64).reshape(-1)]
    if any(abs(v) >= 2**31 for v in out):
        raise SystemExit(f"{name}: a value does not fit int32; change the Q format")
    return out


def _limits(values: np.ndarray, lower: bool) -> list[str]:
    out = []
    for v, p in zip(values, PARAMETERS, strict=True):
        if not np.isfinite(v):
            out.append("INT32_MIN" if lower else "INT32_MAX")
        else:
            out.append(str(_ints(np.array([v * 2 ** (28 if p.unit == "rad" else 16)]), p.name)[0]))
    return out


def _spline(fiber: FiberSpec) -> tuple[int, int, list[int], list[list[float]],
                                         list[tuple[int, int]], list[list[float]]]:
    """The not-a-knot spline through the gratings, as the firmware evaluates it.

    Knots ascending (y_m at x_m). Rows 1..n-2 of the second-derivative system
    (fill.cpp's, the not-a-knot ends folded into the first and last row) are
    swept once here: rp_i = e_i . (y_{i-1}, y_i, y_{i+1}) - alpha_i rp_{i-1},
    M_i = rp_i - cp_i M_{i+1}. A sample s in [x_j, x_{j+1}] is
    (a y_j + b y_{j+1}) / h + ((a^3 - a h^2) M_j + (b^3 - b h^2) M_{j+1}) / (6 h),
    a = x_{j+1} - s, b = s - x_j; M_0 and M_{n-1} (the not-a-knot ends) are
    folded into the end intervals, so a sample reads M_m, M_{m+1} with 1 <= m <= n-3.
    M is kept in y / mm^2 x 2^bits, bits as large as int32 allows for |y| <= 2^30.
    Returns bits, gain bits (every sample below 2^gain_bits x 0.995 times the
    largest |y|), the grating of each knot, the sweep rows [e0, e1, e2, alpha, cp],
    and per sample (j, m) and its [y_j, y_{j+1}, M_m, M_{m+1}] coefficients.
    """
    pos = np.asarray(fiber.grating_arclength_mm, dtype=np.float64)
    order = np.argsort(pos)
    x = pos[order]
    n = x.size
    if n < 4 or np.any(np.diff(x) <= 0.0):
        raise SystemExit("the spline needs at least 4 distinct grating positions")
    h = np.diff(x)
    a, b, c = np.zeros(n), np.zeros(n), np.zeros(n)
    rhs = np.zeros((n, n))  # row i of d = rhs @ y
    for i in range(1, n - 1):
        a[i], b[i], c[i] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
        rhs[i, i - 1 : i + 2] = [6.0 / h[i - 1], -6.0 / h[i - 1] - 6.0 / h[i], 6.0 / h[i]]
    a[1], b[1], c[1] = 0.0, h[0] * (h[0] + h[1]) + 2.0 * h[1] * (h[0] + h[1]), h[1]**2 - h[0]**2
    rhs[1] *= h[1]
    hm, hl = h[n - 3], h[n - 2]
    a[n - 2], b[n - 2], c[n - 2] = hm * hm - hl * hl, hl * (hl + hm) + 2.0 * hm * (hm + hl), 0.0
    rhs[n - 2] *= hm
    cp, alpha, den = np.zeros(n), np.zeros(n), np.ones(n)
    rp = np.zeros((n, n))  # rp_i and M_i as maps of y (unscaled), for the bounds
    for i in range(1, n - 1):
        den[i] = b[i] - a[i] * cp[i - 1]
        cp[i], alpha[i] = c[i] / den[i], a[i] / den[i]
        rp[i] = rhs[i] / den[i] - alpha[i] * rp[i - 1]
    m = np.zeros((n, n))
    m[n - 2] = rp[n - 2]
    for i in range(n - 3, 0, -1):
        m[i] = rp[i] - cp[i] * m[i + 1]
    norm = max(np.abs(rp).sum(1).max(), np.abs(m).sum(1).max())
    bits = int(np.floor(np.log2(1.95 / norm)))  # |rp|, |M| <= 1.95 * 2^30 < 2^31
    scale = 2.0**bits
    y_max = m_max = 2.0**30
    m_max *= norm * scale
    sweep = [[*(rhs[i, i - 1 : i + 2] / den[i] * scale), alpha[i], cp[i]] for i in range(1, n - 1)]
    limit = 2.0**63 - 2.0**61  # for every partial int64 sum of Q1.30 products
    for row in sweep:
        worst = (sum(abs(v) for v in row[:3]) * y_max + abs(row[3]) * m_max) * 2**30
        if max(abs(v) for v in row) >= 2.0 or worst >= limit:
            raise SystemExit("spline sweep: a coefficient or a row's int64 sum is out of range")
    # The ends: M_0 = g0 M_1 + g1 M_2, M_{n-1} = g2 M_{n-2} + g3 M_{n-3}.
    g = [(h[0] + h[1]) / h[1], -h[0] / h[1], (hl + hm) / hm, -hl / hm]
    samples: list[tuple[int, int]] = []
    coef: list[list[float]] = []
    dense = np.zeros((fiber.n_points, n))  # the same spline as a matrix, for the checks
    for i, s in enumerate(np.arange(fiber.n_points) * fiber.spacing_mm):
        j = int(np.clip(np.searchsorted(x, s, side="right") - 1, 0, n - 2))
        aa, bb = x[j + 1] - s, s - x[j]
        cm = [(aa**3 - aa * h[j] ** 2) / (6.0 * h[j]), (bb**3 - bb * h[j] ** 2) / (6.0 * h[j])]
        if j == 0:  # M_0, M_1 -> M_1, M_2
            mm, cmm = 1, [cm[0] * g[0] + cm[1], cm[0] * g[1]]
        elif j == n - 2:  # M_{n-2}, M_{n-1} -> M_{n-3}, M_{n-2}
            mm, cmm = n - 3, [cm[1] * g[3], cm[0] + cm[1] * g[2]]
        else:
            mm, cmm = j, cm
        row = [aa / h[j], bb / h[j], cmm[0] / scale, cmm[1] / scale]
        worst = ((abs(row[0]) + abs(row[1])) * y_max + (abs(row[2]) + abs(row[3])) * m_max) * 2**30
        if max(abs(v) for v in row) >= 2.0 or worst >= limit:
            raise SystemExit("spline: a coefficient or a sample's int64 sum is out of range")
        samples.append((j, mm))
        coef.append(row)
        dense[i, j : j + 2] += row[:2]
        dense[i] += scale * (row[2] * m[mm] + row[3] * m[mm + 1])
    gain = float(np.abs(dense).sum(1).max())
    gain_bits = int(np.ceil(np.log2(gain / 0.995)))
    if gain_bits != 1:  # the sums above assume |sample| < 2^31 for |y| <= 2^30
        raise SystemExit(f"spline: a sample can be {gain:.3f} times the largest value")
    if not np.allclose(dense[:, np.argsort(order)], interpolation_matrix(fiber), atol=1e-12):
        raise SystemExit("spline: the factored form is not the reference's interpolation_matrix")
    return bits, gain_bits, [int(k) for k in order], sweep, samples, coef


def render() -> str:
    glove = load_glove()
    f = glove.fiber
    nominal = f.bragg_nominal_pm
    p = curvature_lsq_matrix(f)  # (3 rows, 3 cores)
    solve = p[None, :, :] / (f.strain_gauge_factor * nominal)[:, None, None]  # per pm
    nominal_q = _ints(nominal * 2**WAVELENGTH_FRAC_BITS, "nominal")
    grating_mm = f.grating_arclength_mm
    if not np.array_equal(grating_mm, np.round(grating_mm)):
        raise SystemExit("grating positions are not whole millimetres; the fill needs them so")
    solve_q = _ints(solve * 2**SOLVE_FRAC_BITS, "solve")
    m_bits, gain_bits, knots, sweep, samples, coef = _spline(f)
    sweep_rows = ["    {" + ", ".join(str(v) for v in _ints(np.array(r) * 2**30, "sweep")) + "},"
                  for r in sweep]
    # Samples run in interval order: interval j holds samples first[j] .. first[j+1]-1.
    js = [j for j, _ in samples]
    if js != sorted(js) or sorted(set(js)) != list(range(f.n_gratings - 1)):
        raise SystemExit("spline: every interval needs samples, in order")
    first = [js.index(j) for j in range(f.n_gratings - 1)] + [len(js)]
    m_of = [dict(samples)[j] for j in range(f.n_gratings - 1)]
    coef_rows = ["    {" + ", ".join(str(v) for v in _ints(np.array(r) * 2**30, "spline")) + "},"
                 for r in coef]
    rows = []
    for k in range(f.n_gratings):
        blk = solve_q[9 * k : 9 * k + 9]
        rows.append("    {{" + "}, {".join(", ".join(str(v) for v in blk[3 * r : 3 * r + 3])
                                          for r in range(3)) + "}},")
    return "\n".join([
        "// Generated by tools/firmware_tables/make_fiber_constants.py from the built-in glove",
        f"// description {glove.glove_model} v{glove.version} (checksum {glove.checksum[:16]}...).",
        "// Do not edit: regenerate.",
        "#pragma once",
        "",
        "#include <cstdint>",
        "",
        "namespace fh::gen {",
        "",
        f"constexpr int kGratings = {f.n_gratings};",
        "constexpr int kCores = 3;",
        f"constexpr int kShapePoints = {f.n_points};",
        f"constexpr int kWavelengthFracBits = {WAVELENGTH_FRAC_BITS};  // wavelengths: pm x 2^8",
        f"constexpr int kSolveFracBits = {SOLVE_FRAC_BITS};",
        "",
        "// Unstrained Bragg wavelength per grating (0 = distal), pm x 2^8.",
        "constexpr int32_t kNominal[kGratings] = {"
        + ", ".join(str(v) for v in nominal_q) + "};",
        "",
        "// Arc position of each grating from shape sample 0 (proximal), whole mm.",
        "constexpr int32_t kGratingMm[kGratings] = {"
        + ", ".join(str(int(v)) for v in grating_mm) + "};",
        "",
        "// [grating][row: common-mode strain, k1 (1/mm), k2 (1/mm)][core], per pm, LSB 2^-46.",
        "constexpr int32_t kSolve[kGratings][3][kCores] = {",
        *rows,
        "};",
        "",
        "// The not-a-knot spline from the gratings to the 1 mm samples (the reference's",
        "// interpolation_matrix, factored; make_fiber_constants.py's _spline). Knot m",
        "// (ascending position) is grating kKnotGrating[m], value y_m.",
        f"constexpr int kSplineMBits = {m_bits};"
        "  // second derivatives M: y / mm^2 x 2^kSplineMBits",
        f"constexpr int kSplineGainBits = {gain_bits};"
        "  // |sample| < 0.995 x 2^kSplineGainBits x max |y|",
        "constexpr uint8_t kKnotGrating[kGratings] = {" + ", ".join(str(k) for k in knots) + "};",
        "// Rows i = 1 .. kGratings-2, Q1.30: rp_i = e0 y_{i-1} + e1 y_i + e2 y_{i+1}",
        "// - alpha rp_{i-1}; then M_i = rp_i - cp M_{i+1}. [e0, e1, e2, alpha, cp].",
        "constexpr int32_t kSplineSweep[kGratings - 2][5] = {",
        *sweep_rows,
        "};",
        "// Interval j (knots j, j+1) holds samples kSplineFirst[j] .. kSplineFirst[j+1]-1 and",
        "// reads second derivatives kSplineM[j] and kSplineM[j]+1 (the ends are folded in).",
        "constexpr uint16_t kSplineFirst[kGratings] = {" + ", ".join(str(v) for v in first) + "};",
        "constexpr uint8_t kSplineM[kGratings - 1] = {" + ", ".join(str(v) for v in m_of) + "};",
        "// Per sample in interval j: value = c0 y_j + c1 y_{j+1} + c2 M_m + c3 M_{m+1} (Q1.30).",
        "constexpr int32_t kSplineCoef[kShapePoints][4] = {",
        *coef_rows,
        "};",
        "",
        "// Hand model joint limits per parameter: angles Q3.28 rad, root translation Q15.16 mm.",
        f"constexpr int32_t kLowerLimit[{len(PARAMETERS)}] = {{"
        + ", ".join(_limits(LOWER_LIMITS, True)) + "};",
        f"constexpr int32_t kUpperLimit[{len(PARAMETERS)}] = {{"
        + ", ".join(_limits(UPPER_LIMITS, False)) + "};",
        "",
        "}  // namespace fh::gen",
        "",
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(render(), encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
