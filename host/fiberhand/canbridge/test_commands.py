"""The CLI commands' errors in words and exit codes (the working path: test_processes.py)."""

from __future__ import annotations

import pytest

from fiberhand.cli import main


def test_errors_come_back_in_words(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["can-monitor", "--channel", "fh-empty", "--timeout", "0.3", "--quiet"]) == 2
    captured = capsys.readouterr()
    assert "received 0 pose frames" in captured.out
    assert "no fiberhand pose frame on virtual fh-empty" in captured.err
    assert main(["can-monitor", "--no-fd"]) == 2
    assert "classic CAN's 8 bytes cannot carry them" in capsys.readouterr().err
    assert main(["can-monitor", "--interface", "no-such-bus"]) == 2
    assert "cannot open the CAN bus (no-such-bus)" in capsys.readouterr().err
    assert main(["can-monitor", "--base-id", "0x7FC"]) == 2
    assert "does not leave room for 5 11-bit ids" in capsys.readouterr().err
    assert main(["can-bridge", "--port", "socket://127.0.0.1:1", "--timeout", "0.5"]) == 2
    assert "device: cannot open socket://127.0.0.1:1" in capsys.readouterr().err
    assert main(["can-bridge", "--port", "socket://127.0.0.1:1", "--session", "none.mcap"]) == 2
    assert "none.mcap does not exist" in capsys.readouterr().err
