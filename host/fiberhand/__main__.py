"""``python -m fiberhand``: the ``fiberhand`` command (fiberhand.cli.main).

Run as ``-m fiberhand``, not ``-m fiberhand.cli``: the latter would load cli.py
twice (as ``__main__`` and as ``fiberhand.cli``), and an error raised by a
command module would be another class than the one ``main`` catches.
"""

import sys

from fiberhand.cli import main

sys.exit(main())
