"""`python -m benchmarks [--quick] [--tiny] [--no-peers] [--out PATH] [--png PATH]`."""

from __future__ import annotations

import argparse
from pathlib import Path

import json

from . import plot, run, save

HERE = Path(__file__).parent


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats (under a minute)")
    parser.add_argument("--tiny", action="store_true", help="tiny sizes only (the smoke test)")
    parser.add_argument("--no-peers", action="store_true", help="skip mpe2 / vmas even when importable")
    parser.add_argument("--out", default=str(HERE / "results.json"), help="results JSON path")
    parser.add_argument("--png", default=str(HERE / "scaling.png"), help="scaling plot path")
    args = parser.parse_args(argv)
    res = run(quick=args.quick, tiny=args.tiny, peers=not args.no_peers)
    save(res, args.out)
    before = HERE / "results_before.json"  # the numbers of the version before issue 5, if kept
    msg = plot(res, args.png, json.loads(before.read_text()) if before.exists() else None)
    print(f"\nresults: {args.out}" + (f"\n{msg}" if msg else f"\nplot: {args.png}"))


if __name__ == "__main__":
    main()
