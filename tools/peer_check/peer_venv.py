"""Build the peer check's own venv (default build/peer-venv): Python 3.12/3.13 + pymomentum-core.

pymomentum-core ships wheels for CPython 3.12 and 3.13 only, so this venv is
apart from build/venv. It installs pymomentum-core and host's own
dependencies (read from host/pyproject.toml) with ``--no-deps`` (pymomentum's
declared dependencies pull in far more than its geometry and solver need),
then our package editable. A stamp records what was installed; a second run
with the same inputs does nothing.

Usage: peer_venv.py VENV_DIR. Interpreter search order: $PEER_PYTHON,
python3.13 / python3.12 on PATH, then pyenv's versions/3.13* and 3.12*.
Exit 1 with a one-line message when no suitable interpreter is found or an
install fails. Standard library only: it runs under any python3 >= 3.11.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

#: The version the figures in README.md were measured with.
PYMOMENTUM = "pymomentum-core==0.1.114.post0"
SUPPORTED = ((3, 12), (3, 13))
REPO = Path(__file__).resolve().parents[2]
HOST = REPO / "host"


def _version(python: str) -> tuple[int, int] | None:
    """(major, minor) of ``python`` if it runs and has venv, else None."""
    try:
        out = subprocess.run(
            [python, "-c", "import sys, venv; print(*sys.version_info[:2])"],
            capture_output=True, text=True, timeout=30, check=True,
        ).stdout.split()
    except (OSError, subprocess.SubprocessError):
        return None
    return (int(out[0]), int(out[1])) if len(out) == 2 else None


def _pyenv_root() -> Path:
    pyenv = shutil.which("pyenv")
    if pyenv:
        try:
            out = subprocess.run([pyenv, "root"], capture_output=True, text=True, timeout=30)
            if out.returncode == 0 and out.stdout.strip():
                return Path(out.stdout.strip())
        except (OSError, subprocess.SubprocessError):
            pass
    return Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv"))


def candidates() -> list[str]:
    found: list[str] = []
    if os.environ.get("PEER_PYTHON"):
        found.append(os.environ["PEER_PYTHON"])
    for name in ("python3.13", "python3.12"):
        path = shutil.which(name)
        if path:
            found.append(path)
    versions = _pyenv_root() / "versions"
    for major_minor in ("3.13", "3.12"):
        # Newest patch release first; a shim on PATH may not be active, these are real binaries.
        for d in sorted(versions.glob(f"{major_minor}*"), reverse=True):
            found.append(str(d / "bin" / "python"))
    return found


def find_python() -> str | None:
    for python in candidates():
        if _version(python) in SUPPORTED:
            return python
    return None


def requirements() -> list[str]:
    with open(HOST / "pyproject.toml", "rb") as f:
        host_deps = list(tomllib.load(f)["project"]["dependencies"])
    return [PYMOMENTUM, *host_deps]


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: peer_venv.py VENV_DIR", file=sys.stderr)
        return 2
    venv = Path(argv[1])
    python = venv / "bin" / "python"
    reqs = requirements()
    stamp_text = "\n".join([*reqs, hashlib.sha256((HOST / "pyproject.toml").read_bytes())
                            .hexdigest()]) + "\n"
    stamp = venv / ".peer-stamp"
    if stamp.is_file() and stamp.read_text() == stamp_text and _version(str(python)) in SUPPORTED:
        return 0
    if _version(str(python)) not in SUPPORTED:
        base = find_python()
        if base is None:
            print("peer-check: pymomentum-core needs Python 3.12 or 3.13 and none was found "
                  "(set PEER_PYTHON, or e.g. `pyenv install 3.12`)", file=sys.stderr)
            return 1
        print(f"peer-check: creating {venv} with {base}")
        shutil.rmtree(venv, ignore_errors=True)
        subprocess.run([base, "-m", "venv", str(venv)], check=True)
    pip = [str(python), "-m", "pip", "install", "-q", "--disable-pip-version-check", "--no-deps"]
    print(f"peer-check: installing {' '.join(reqs)} (about 350 MB) and host (editable)")
    for args in (reqs, ["-e", str(HOST)]):
        if subprocess.run([*pip, *args]).returncode != 0:
            print(f"peer-check: `pip install {' '.join(args)}` failed in {venv}", file=sys.stderr)
            return 1
    stamp.write_text(stamp_text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
