"""Bag maintenance: ``scripts/bag recover DIR`` completes the bag a crashed recorder left.

A recorder killed mid-run (SIGKILL, power loss, OOM) leaves its MCAP file without summary and
footer. gdpsr's own reader (:func:`gdpsr_agent.recording.read_bag`) and a resumed agent take
such a bag as it is, but readers that start from the footer (``rosbags``' AnyReader,
``ros2 bag info``/``play``) refuse it. ``recover`` rewrites each such file complete, keeping
every committed trajectory and every message of the file's complete chunks, and rewrites
``metadata.yaml`` with the counts of what the bag then holds (see
:func:`gdpsr_agent.recorder.recover_bag`). The original file is replaced only once its
complete copy is on disk and reads back; a damaged bag is refused and left untouched.

Usage (``scripts/bag`` sources scripts/env.sh first)::

    scripts/bag recover runs/<stamp>/bag            # complete it in place
    scripts/bag recover --dry-run runs/<stamp>/bag  # say what would be done, write nothing

Exit status: 0 recovered or already complete, 1 refused (the reason on stderr), 2 usage.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from gdpsr_agent.recorder import recover_bag
from gdpsr_agent.recording import BagError


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``scripts/bag``."""
    parser = argparse.ArgumentParser(prog="scripts/bag", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser(
        "recover",
        help="complete the MCAP files a crashed recorder left (summary, footer, counts)",
    )
    rec.add_argument("bags", nargs="+", metavar="DIR", help="bag folder(s)")
    rec.add_argument("--dry-run", action="store_true", help="check and report; write nothing")
    rec.add_argument(
        "--no-fsync", action="store_true", help="do not fsync the rewritten files (faster)"
    )
    args = parser.parse_args(argv)
    status = 0
    for bag in args.bags:
        try:
            print(recover_bag(bag, dry_run=args.dry_run, fsync=not args.no_fsync))
        except (BagError, OSError) as exc:
            print(f"scripts/bag recover: {exc}", file=sys.stderr)
            status = 1
    return status


if __name__ == "__main__":
    raise SystemExit(main())
