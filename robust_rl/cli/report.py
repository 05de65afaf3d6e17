"""``robust-rl report``: tables and figures from a sweep's results."""

from __future__ import annotations


def add_parser(sub) -> None:
    r = sub.add_parser("report", help="tables and figures from a sweep's results")
    r.add_argument("dir", help="a sweep's --out folder")
    r.set_defaults(func=run)


def run(args) -> int:
    from robust_rl.eval.report import report

    path = report(args.dir)
    print(path)
    return 0
