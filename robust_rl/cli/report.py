"""``robust-rl report``: tables and figures from a sweep's results."""

from __future__ import annotations

from robust_rl.cli._common import positive_int


def add_parser(sub) -> None:
    r = sub.add_parser("report", help="tables and figures from a sweep's results")
    r.add_argument("dir", help="a sweep's --out folder")
    r.add_argument("--video", action="store_true", help="also film each agent's worst attacked episode (nominal "
                   "beside attacked, δ per actuator) as a GIF in the report; needs pip install 'robust-rl[video]'")
    r.add_argument("--video-steps", type=positive_int, default=300, help="at most this many steps per video")
    r.set_defaults(func=run)


def run(args) -> int:
    from robust_rl.eval.report import report

    path = report(args.dir, video=args.video, video_steps=args.video_steps)
    print(path)
    return 0
