"""The x86 device process (``fiberhand-fw-sim``) as tests, tools and the demo
start it: on a free loopback port, its flash in a file, provisioned with the
unlock secret a station key derives for its glove id (`unlock.device_secret`).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from fiberhand.device.unlock import device_secret
from fiberhand.firmware.replay import firmware_binary


class SimDevice:
    """``fiberhand-fw-sim --listen 127.0.0.1:0 --flash FLASH --glove-id ID``; ``url``
    is its pyserial URL. ``station_key``: provision the secret (else it is never
    unlockable); ``extra``: further arguments, e.g. ``--power-cut-after N``."""

    def __init__(self, flash: Path, glove_id: str, station_key: bytes | None,
                 *extra: str) -> None:
        self.flash = flash
        args = [str(firmware_binary("fiberhand-fw-sim")), "--listen", "127.0.0.1:0", "--flash",
                str(flash), "--glove-id", glove_id]
        if station_key is not None:
            secret = flash.with_suffix(".secret")
            secret.write_text(device_secret(station_key, glove_id.encode()).hex() + "\n",
                              encoding="utf-8")
            args += ["--secret-file", str(secret)]
        self.proc = subprocess.Popen([*args, *extra], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line.startswith("listening on "):
            self.stop()
            raise RuntimeError(f"fiberhand-fw-sim did not start: {line!r}")
        self.address = line.split()[-1]
        self.url = "socket://" + self.address

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)

    def __enter__(self) -> SimDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
