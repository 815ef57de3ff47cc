"""Where the simulator's input data lives: ``<repo>/data`` (see its README.md).

The recorded motion and the anthropometric table ship with the repository, so
the default dataset needs nothing else. Override the folder with an explicit
``path`` argument or the ``FIBERHAND_DATA_DIR`` environment variable.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "FIBERHAND_DATA_DIR"
#: This file is <repo>/host/fiberhand/simulator/data.py.
_REPO_ROOT = Path(__file__).resolve().parents[3]
DEFAULT_DATA_DIR = _REPO_ROOT / "data"


class DataNotFoundError(FileNotFoundError):
    """The data directory (or a file in it) is missing; the message says how to fix it."""


def data_dir(path: str | Path | None = None) -> Path:
    """The data directory: ``path``, else ``$FIBERHAND_DATA_DIR``, else the default.

    Raises `DataNotFoundError` naming the directory tried and how to point
    elsewhere. Cost: one ``stat``.
    """
    if path is not None:
        where, how = Path(path), "the path argument"
    elif os.environ.get(ENV_VAR):
        where, how = Path(os.environ[ENV_VAR]), f"${ENV_VAR}"
    else:
        where, how = DEFAULT_DATA_DIR, "the default (<repo>/data)"
    if not where.is_dir():
        raise DataNotFoundError(
            f"data directory {where} (from {how}) does not exist; restore the repository's "
            f"data/ folder or set {ENV_VAR} to a folder in the same layout"
        )
    return where


def data_file(relative: str, path: str | Path | None = None) -> Path:
    """A file inside the data directory; `DataNotFoundError` if it is missing."""
    file = data_dir(path) / relative
    if not file.is_file():
        raise DataNotFoundError(f"data file {file} is missing")
    return file
