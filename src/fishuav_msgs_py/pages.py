"""The command line of a generated documentation page: print it, write it, or check that a file is current."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path


def page_main(render: Callable[[], str], description: str, command: str, argv: Sequence[str] | None = None) -> int:
    """``--out FILE`` writes the page, ``--check`` exits 1 when FILE differs (naming ``command`` to remake it),
    neither prints it."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", type=Path, default=None, help="write here (default: stdout)")
    parser.add_argument("--check", action="store_true", help="exit 1 if --out differs from the generated page")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        if args.out is None or not args.out.exists() or args.out.read_text() != text:
            print(f"{args.out}: out of date; run {command} --out {args.out}", file=sys.stderr)
            return 1
        return 0
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text)
    return 0
