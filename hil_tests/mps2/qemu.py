"""QEMU's mps2-an386 running the firmware images of firmware/platform/mps2/.

Every run is under a timeout. The images' arguments go through semihosting
(``-semihosting-config arg=...``), their console (semihosting) is QEMU's stderr,
and the device image's UART0 is a TCP server socket for the host's real client.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def image(name: str) -> Path:
    """An image of the MCU build (FIBERHAND_MPS2_DIR overrides build/firmware-mps2)."""
    build = Path(os.environ.get("FIBERHAND_MPS2_DIR", REPO / "build" / "firmware-mps2"))
    path = build / "platform" / "mps2" / f"{name}.elf"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: build it with `make firmware-mps2`")
    return path


def qemu_command(elf: Path, args: list[str], *, serial: str = "none",
                 icount: bool = False) -> list[str]:
    qemu = shutil.which("qemu-system-arm")
    if qemu is None:
        raise FileNotFoundError("qemu-system-arm is missing: `make firmware-mps2` installs it")
    for a in args:
        if " " in a:
            raise ValueError(f"semihosting arguments are split at spaces: {a!r}")
    semihosting = ",".join(["enable=on", "target=native", f"arg={elf.stem}",
                            *(f"arg={a.replace(',', ',,')}" for a in args)])
    return [qemu, "-M", "mps2-an386", "-kernel", str(elf), "-display", "none",
            "-monitor", "none", "-serial", serial, "-semihosting-config", semihosting,
            *(["-icount", "shift=0"] if icount else [])]


@dataclass
class Run:
    returncode: int
    console: str


def run_image(name: str, args: list[str], timeout_s: float, *, icount: bool = False) -> Run:
    """Run an image to its end; a hang raises subprocess.TimeoutExpired."""
    proc = subprocess.run(qemu_command(image(name), args, icount=icount), capture_output=True,
                          text=True, timeout=timeout_s)
    return Run(proc.returncode, proc.stderr + proc.stdout)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Board:
    """fiberhand-mps2 on QEMU, its UART0 on socket://127.0.0.1:PORT."""

    def __init__(self, args: list[str], timeout_s: float = 600.0) -> None:
        self.port = free_port()
        self.url = f"socket://127.0.0.1:{self.port}"
        serial = f"tcp:127.0.0.1:{self.port},server=on,wait=off"
        self.proc = subprocess.Popen(qemu_command(image("fiberhand-mps2"), args, serial=serial),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self._deadline = time.monotonic() + timeout_s
        self._wait_listening()

    def _wait_listening(self) -> None:
        for _ in range(200):
            if self.proc.poll() is not None:
                raise RuntimeError(f"QEMU ended ({self.proc.returncode}): {self.console()}")
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return
            except OSError:
                time.sleep(0.05)
        raise TimeoutError("QEMU's UART socket never opened")

    def wait(self, timeout_s: float) -> int:
        return self.proc.wait(timeout=min(timeout_s, max(0.0, self._deadline - time.monotonic())))

    def kill(self) -> None:
        """Pull the plug: SIGKILL, nothing flushed (a power cut)."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)

    def console(self) -> str:
        if self.proc.poll() is None or self.proc.stderr is None:
            return ""
        return self.proc.stderr.read()
