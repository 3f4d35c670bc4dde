"""The ``evofleet`` command."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    del argv
    print("evofleet: not yet wired", file=sys.stderr)
    return 2
