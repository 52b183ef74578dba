"""Splice a benchmark's markdown output into ``benchmarks/RESULTS.md`` (not a test).

    python benchmarks/update_results.py --section paper_tables --from out/paper_tables.md

RESULTS.md marks each generated block with ``<!-- BEGIN <section> -->`` and
``<!-- END <section> -->`` lines; everything between them is replaced by the file's contents, and
everything outside them (the hand-written reading of the figures) is kept. A section that is not
marked yet is appended at the end of the file with its markers. ``make bench`` runs the
benchmarks and then this script.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def splice(text: str, section: str, block: str) -> str:
    """``text`` with the block between ``section``'s markers replaced by ``block``."""
    begin, end = f"<!-- BEGIN {section} -->", f"<!-- END {section} -->"
    body = f"{begin}\n{block.rstrip()}\n{end}"
    if begin not in text:
        return text.rstrip() + "\n\n" + body + "\n"
    head, rest = text.split(begin, 1)
    if end not in rest:
        raise ValueError(f"{RESULTS.name}: {begin} has no matching {end}")
    return head + body + rest.split(end, 1)[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--section", required=True, help="marker name, e.g. paper_tables")
    ap.add_argument("--from", dest="source", required=True, type=Path, help="markdown file to splice in")
    ap.add_argument("--results", type=Path, default=RESULTS, help="the results file (default: benchmarks/RESULTS.md)")
    args = ap.parse_args(argv)
    if not args.source.is_file():
        print(f"error: {args.source}: not found", file=sys.stderr)
        return 2
    text = args.results.read_text() if args.results.exists() else "# Benchmark results\n"
    args.results.write_text(splice(text, args.section, args.source.read_text()))
    print(f"updated {args.results} [{args.section}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
