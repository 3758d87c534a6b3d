"""The `sma-lab` command: reproduce | fit | rig-data.

Exit status 0 on success, 2 on bad input with a one-line message naming the problem.
"""

from __future__ import annotations

import argparse
import sys


class UsageError(ValueError):
    """Bad input from the command line (exit status 2)."""


def _cmd_reproduce(args) -> int:
    from .reproduce import reproduce

    res = reproduce(args.out, quick=args.quick, sections=args.section)
    print(f"wrote {args.out}/results.json ({', '.join(k for k in res if k not in ('quick', 'sma_lab_version', 'timings_s'))})")
    return 0


# (anchor: rig-data command)
# (anchor: fit command)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sma-lab", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("reproduce", help="regenerate the paper's tables and figures")
    r.add_argument("--out", required=True, help="output folder (results.json and figures)")
    r.add_argument("--quick", action="store_true", help="small budgets for a smoke run")
    r.add_argument("--section", action="append", help="run only this section (repeatable)")
    r.set_defaults(func=_cmd_reproduce)

    # (anchor: rig-data parser)
    # (anchor: fit parser)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"sma-lab {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
