"""Entry point of every child of ``evofleet up``: ``python -m evofleet._child MODULE...``.

The child is a fresh interpreter (zenoh sessions are not fork-safe: nothing of the launcher
is copied into it). It imports the modules its role needs while the launcher is still
configuring the run, then reads its command line, one JSON array, from stdin and runs it as
``evofleet`` would. A child whose stdin closes before a command line arrives (the run never
started) exits quietly. A crash goes to the child's own log as well, since its stderr may not
be watched.
"""

from __future__ import annotations

import importlib
import json
import logging
import sys

__all__ = ["main"]


def main(warm: list[str]) -> int:
    for module in warm:
        importlib.import_module(module)
    line = sys.stdin.readline()
    if not line:
        return 0
    argv = json.loads(line)
    from .cli import main as run_command

    try:
        return run_command(argv)
    except Exception:  # not SystemExit: a refused command line says why on stderr itself
        logging.getLogger("evofleet").exception("%s crashed", argv[0])
        raise


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
