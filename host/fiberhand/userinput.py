"""What every command shares about its user's input: the one-line error and the argument types.

A command checks its arguments before it starts any work: argparse applies
these types while parsing (a bad value ends in ``fiberhand CMD: error: ...``,
exit 2, before anything runs), and a problem found later is a `UserError`,
printed as one line by `fiberhand.cli.main` (exit 2). Nothing here imports
the rest of the package, so every command module can use it without a cycle.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path
from urllib.parse import urlsplit

EXIT_USER_ERROR = 2


class UserError(Exception):
    """A problem the user can fix; printed as one line, exit status 2."""


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def int_range(low: int, high: int) -> Callable[[str], int]:
    """An argparse type: an integer in [low, high]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in {low}..{high}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def positive_seconds(text: str) -> float:
    """A finite duration > 0 (seconds); NaN, infinity and words are refused."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text}")
    return value


def output_file(text: str) -> Path:
    """A file to write: its folder exists and is writable, and it is not itself a folder.

    Checked while parsing, so a long run cannot end in a path it cannot write.
    """
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a directory, expected a file name")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise argparse.ArgumentTypeError(f"directory {parent} is not writable")
    return path


def input_file(text: str) -> Path:
    """A file to read: it exists, is a file and is readable."""
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{path} does not exist")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a directory, expected a file")
    if not os.access(path, os.R_OK):
        raise argparse.ArgumentTypeError(f"{path} is not readable")
    return path


def port_url(text: str) -> str:
    """A serial device path or a pyserial URL; ``socket://`` needs host:port, port 1..65535."""
    if "://" not in text:
        return text
    scheme = text.split("://", 1)[0]
    if scheme != "socket":
        return text  # pyserial's other handlers (rfc2217, loop, ...) check their own
    parts = urlsplit(text)
    try:
        port = parts.port
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text}: the port must be a number in 1..65535") \
            from None
    if not parts.hostname or port is None or not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text}: expected socket://HOST:PORT, port 1..65535")
    return text
