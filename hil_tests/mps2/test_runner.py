"""The on-target test runner (fh_mps2_tests) under QEMU: it must print its closing
"N passed, N failed" line with no failure and exit 0, within a timeout, so a crash
(fault: exit 4) or a hang fails as well as a failed check."""

from __future__ import annotations

import json
import re

import pytest

from .qemu import REPO, run_image

pytestmark = pytest.mark.qemu

GOLDEN = REPO / "firmware" / "tests" / "golden"
CLOSING = re.compile(r"^(\d+) passed, (\d+) failed$", re.MULTILINE)


def test_on_target_checks_pass() -> None:
    digests = json.loads((GOLDEN / "goldens.json").read_text())["files"]
    args = ["--golden", str(GOLDEN)]
    for name in ("link.bin", "calibration.bin", "proto.bin"):
        args += ["--sha256", name, digests[name]["sha256"]]
    run = run_image("fh_mps2_tests", args, timeout_s=120)
    closing = CLOSING.findall(run.console)
    assert closing, f"no closing line (crash or hang?):\n{run.console}"
    passed, failed = map(int, closing[-1])
    assert failed == 0 and passed >= 6, run.console
    assert run.returncode == 0, run.console
