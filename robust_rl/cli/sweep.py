"""``robust-rl sweep``: run a benchmark grid (resumable)."""

from __future__ import annotations

from robust_rl.cli._common import positive_int


def add_parser(sub) -> None:
    s = sub.add_parser("sweep", help="run a benchmark grid (resumable)")
    s.add_argument("grid", help="eval/GRID.yaml")
    s.add_argument("--out", required=True, help="results folder (rerun to resume)")
    s.add_argument("--workers", type=positive_int, default=1)
    s.add_argument("--backend", default="local", choices=["local", "ray"])
    s.add_argument("--no-progress", action="store_true")
    s.set_defaults(func=run)


def run(args) -> int:
    from robust_rl.eval.sweep import sweep

    out = sweep(args.grid, args.out, workers=args.workers, backend=args.backend, progress=not args.no_progress)
    print(out)
    return 0
