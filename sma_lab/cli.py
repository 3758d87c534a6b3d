"""The `sma-lab` command: reproduce | fit | rig-data | student | site.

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
    sections = [k for k in res if k not in ("quick", "sma_lab_version", "timings_s")]
    print(f"wrote {args.out}/results.json ({', '.join(sections)})")
    return 0


def _cmd_student(args) -> int:
    from .course import make_student

    written = make_student(args.src, args.out)
    print(f"wrote {len(written)} student notebooks into {args.out}")
    return 0


def _cmd_site(args) -> int:
    from .course import build_site

    pages = build_site(args.src, args.out, names=args.notebook)
    print(f"built {len(pages)} pages ({sum(pages.values())} figures) into {args.out}/index.html")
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

    st = sub.add_parser("student", help="write student copies of the notebooks (solutions stubbed)")
    st.add_argument("--src", default="notebooks", help="instructor notebooks (default: notebooks)")
    st.add_argument("--out", default="student", help="output folder (default: student)")
    st.set_defaults(func=_cmd_student)

    si = sub.add_parser("site", help="execute the notebooks and build the static course site")
    si.add_argument("--src", default="notebooks")
    si.add_argument("--out", default="site")
    si.add_argument("--notebook", action="append", help="build only this notebook (repeatable)")
    si.set_defaults(func=_cmd_site)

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
