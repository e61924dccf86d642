"""The ``tflex`` command: ``serve | run | sweep | target``."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    print(f"tflex: not yet wired ({args})", file=sys.stderr)
    return 2
