"""``robust-rl leaderboard``: submit a model to a track, verify an entry, record an external evaluation, build
the site, list the board."""

from __future__ import annotations

from pathlib import Path

from robust_rl.cli._common import Parser, positive_int
from robust_rl.errors import UserError


def add_parser(sub) -> None:
    lb = sub.add_parser("leaderboard", help="the robustness leaderboard: submit, verify, build, list")
    lsub = lb.add_subparsers(dest="leaderboard_command", required=True, parser_class=Parser)
    s = lsub.add_parser("submit", help="run the protocol on an SB3 model zip (loaded without unpickling, in a "
                                       "resource-limited child) and write its entry")
    s.add_argument("model", help="the .zip SB3's model.save wrote (never unpickled), or zoo:NAME, a shipped agent "
                                 "(see `robust-rl zoo list`): its env, algo and observation statistics come from "
                                 "its card, its files checked against the card's sha256")
    s.add_argument("--env", default=None, help="the track's env id, e.g. Hopper-v5 (required unless zoo:NAME)")
    s.add_argument("--algo", default=None, help="ppo, a2c, sac, td3, ddpg or ddqn (required unless zoo:NAME)")
    s.add_argument("--name", default=None, help="entry name (its file name; required unless zoo:NAME, whose "
                                                "default is NAME)")
    s.add_argument("--obs-norm", default=None, metavar="STATS.npz",
                   help="observation statistics as .npz (mean, var, clip_obs, epsilon); see convert-stats. For "
                        "zoo:NAME, its vecnormalize.pkl converted (into --work-dir, or runs/leaderboard/zoo-stats/)")
    s.add_argument("--dry-run", action="store_true",
                   help="print what would be submitted (model, sha256, statistics, env, algo, name) and stop")
    s.add_argument("--threat", default="action-l2l2-h5", help="threat model of the track (attacks/<name>.yaml)")
    s.add_argument("--quick", action="store_true", help="3 episodes per cell and a short adversary training: a "
                                                         "smoke test, marked quick and never ranked")
    s.add_argument("--out", default="results/leaderboard", help="entries root (default results/leaderboard)")
    s.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="run cells locally or as Ray tasks (an existing cluster: set RAY_ADDRESS)")
    s.add_argument("--workers", type=positive_int, default=1, help="parallel cells (local pool or Ray CPUs)")
    s.add_argument("--work-dir", default=None, help="cell cache (default runs/leaderboard/<track>/<name>); "
                                                    "rerun the same command to resume")
    s.add_argument("--provenance", default=None, metavar="FILE",
                   help="YAML/JSON with training: (recipe, seeds, shipped_seed, selection, rule) and claimed: "
                        "(robust_auc, clean, worst per budget, source); a zoo agent's training comes from its card")
    s.add_argument("--prev-action", action="store_true",
                   help="a memory agent, trained seeing the previous executed action (a recipe with prev_action: "
                        "true): every env it is evaluated on appends that action; recorded in the entry")
    s.add_argument("--no-progress", action="store_true", help="no progress bars (for logs)")
    s.add_argument("--allow-dirty", action="store_true",
                   help="submit a full entry from a tree with uncommitted changes (a local experiment: the entry "
                        "is marked dirty and never ranked)")
    ae = lsub.add_parser("add-evaluation", help="record someone's attack on an entry's own seeds (validated, "
                                                "appended atomically); the board ranks by the lowest score")
    ae.add_argument("entry", help="results/leaderboard/<track>/<name>.json")
    ae.add_argument("evaluation", help="JSON: by, attack, date, commit and/or url, seeds (the entry's attack "
                                       "seeds), budgets: [{budget, returns: one worst-case return per seed}]")
    v = lsub.add_parser("verify", help="re-run an entry and compare it exactly (deterministic protocol)")
    v.add_argument("entry", help="results/leaderboard/<track>/<name>.json")
    v.add_argument("--model", default=None, help="the submitted zip (default: the path the entry recorded)")
    v.add_argument("--obs-norm", default=None, metavar="STATS.npz", help="its statistics (default: as recorded)")
    v.add_argument("--backend", choices=("local", "ray"), default="local")
    v.add_argument("--workers", type=positive_int, default=1)
    v.add_argument("--no-progress", action="store_true", help="no progress bars (for logs)")
    v.add_argument("--check-only", action="store_true",
                   help="validate the file (schema, per-seed worst case, AUC) without re-running")
    b = lsub.add_parser("build", help="render the static site from the entries")
    b.add_argument("--out", required=True, metavar="SITE", help="output folder (open SITE/index.html)")
    b.add_argument("--root", default="results/leaderboard", help="entries root")
    li = lsub.add_parser("list", help="print the board, one table per track")
    li.add_argument("--root", default="results/leaderboard", help="entries root")
    li.add_argument("--markdown", action="store_true", help="print Markdown tables (the README's)")
    cm = lsub.add_parser("compare", help="entry A against entry B of the same track (hardened vs vanilla): paired "
                                         "differences, probability of improvement, the hardening targets")
    cm.add_argument("a", help="results/leaderboard/<track>/<A>.json")
    cm.add_argument("b", help="results/leaderboard/<track>/<B>.json (the baseline)")
    cm.add_argument("--json", action="store_true", help="print the comparison as JSON")
    c = lsub.add_parser("convert-stats", help="convert YOUR OWN vecnormalize.pkl to the .npz submissions use "
                                              "(this unpickles it: only for files you saved)")
    c.add_argument("pkl", help="vecnormalize.pkl written by VecNormalize.save")
    c.add_argument("--out", default=None, help="output .npz (default: beside the pickle)")
    lb.set_defaults(func=run)


def run(args) -> int:
    return {"submit": _submit, "verify": _verify, "build": _build, "list": _list,
            "convert-stats": _convert, "compare": _compare,
            "add-evaluation": _add_evaluation}[args.leaderboard_command](args)


def _add_evaluation(args) -> int:
    from robust_rl.leaderboard.external import add_evaluation
    from robust_rl.leaderboard.provenance import recorded_names

    path, low = add_evaluation(args.entry, args.evaluation)
    import json

    e = json.loads(path.read_text())
    evals = e["external_evaluations"]
    moved = (f"lowest robust AUC {low['robust_auc']['mean']:.3f} (measured {e['robust_auc']['mean']:.3f}; lowered by "
             f"{', '.join(recorded_names(evals, low['lowered_by']))})" if low["lowered"] else
             f"robust AUC unchanged at {e['robust_auc']['mean']:.3f} (no seed below the entry's worst case)")
    print(f"{e['track']}/{e['name']}: {len(evals)} external evaluation(s); {moved} -> {path}")
    return 0


def _compare(args) -> int:
    import json

    from robust_rl.leaderboard.compare import compare_entries_pair, format_comparison
    from robust_rl.leaderboard.entry import load_entry

    c = compare_entries_pair(load_entry(args.a), load_entry(args.b))
    print(json.dumps(c, indent=1) if args.json else format_comparison(c))
    return 0


ZOO_STATS_DIR = Path("runs") / "leaderboard" / "zoo-stats"


def _zoo_name(name: str) -> str:
    """``name`` if the zoo ships it; a one-line UserError listing the close names otherwise."""
    import difflib

    from robust_rl.agents.zoo import zoo_names

    names = zoo_names()
    if name in names:
        return name
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
    if not close:  # a shorter name (ppo-Hopper for ppo-Hopper-v5) or another case
        close = [n for n in names if name and name.lower() in n.lower()][:3]
    hint = (f"close names: {', '.join('zoo:' + n for n in close)}" if close else
            f"the zoo has {', '.join('zoo:' + n for n in names)}")
    raise UserError(f"no zoo agent named {name!r}; {hint} (see `robust-rl zoo list`)")


def resolve_submission(model: str, *, env: str | None, algo: str | None, name: str | None,
                       obs_norm: str | None, stats_dir: str | Path | None = None) -> dict:
    """What ``leaderboard submit`` submits: ``{"model": Path, "env", "algo", "name", "obs_norm": Path | None,
    "convert": the zoo's vecnormalize.pkl to convert into ``obs_norm`` first, or None, "zoo": NAME or None}``.

    ``model`` ``zoo:NAME``: the shipped agent's model.zip, after every file of it is checked against its card's
    sha256; ``env``/``algo`` default to the card's (a different one is refused: that is another agent's track),
    ``name`` to NAME, and, when the card lists a vecnormalize.pkl, ``obs_norm`` to its conversion
    ``<stats_dir>/NAME.npz`` (the zoo's own file, so converting it unpickles nothing of a stranger's). Otherwise
    ``env``, ``algo`` and ``name`` are required. Bad input: a one-line UserError naming the value and the fix."""
    if not str(model).startswith("zoo:"):
        missing = [flag for flag, v in (("--env", env), ("--algo", algo), ("--name", name)) if not v]
        if missing:
            raise UserError(f"leaderboard submit {model}: {', '.join(missing)} required for a model file (zoo:NAME "
                            "reads them from its card)")
        return {"model": Path(model), "env": env, "algo": algo, "name": name,
                "obs_norm": Path(obs_norm) if obs_norm else None, "convert": None, "zoo": None}
    from robust_rl.agents.registry import canonical_algo
    from robust_rl.agents.zoo import checked_zoo_model_path, zoo_card

    zoo = _zoo_name(str(model)[4:])
    path = checked_zoo_model_path(zoo)
    card = zoo_card(zoo)
    card_env, card_algo = card.get("env_id"), card.get("algo")
    if not card_env or not card_algo:
        raise UserError(f"zoo:{zoo}'s card names no env_id/algo; pass --env and --algo")
    if env is not None and env != card_env:
        raise UserError(f"--env {env} disagrees with zoo:{zoo}, an agent of {card_env}; drop --env or pass "
                        f"--env {card_env}")
    if algo is not None and canonical_algo(algo) != canonical_algo(card_algo):
        raise UserError(f"--algo {algo} disagrees with zoo:{zoo}, a {card_algo} agent; drop --algo or pass "
                        f"--algo {card_algo}")
    convert = None
    if obs_norm:
        stats = Path(obs_norm)
    elif "vecnormalize.pkl" in (card.get("sha256") or {}):  # checked above, with the model
        convert = path.parent / "vecnormalize.pkl"
        stats = Path(stats_dir if stats_dir is not None else ZOO_STATS_DIR) / f"{zoo}.npz"
    else:
        stats = None
    return {"model": path, "env": card_env, "algo": canonical_algo(card_algo), "name": name or zoo,
            "obs_norm": stats, "convert": convert, "zoo": zoo}


def _convert_zoo_stats(plan: dict) -> None:
    """The zoo agent's vecnormalize.pkl (checked against its card) as the ``.npz`` the submission reads."""
    import contextlib
    import io

    from robust_rl.security.safe_stats import convert_stats

    with contextlib.redirect_stderr(io.StringIO()):  # the warning is for strangers' files; this one is the zoo's
        convert_stats(plan["convert"], plan["obs_norm"])
    print(f"zoo:{plan['zoo']}: its vecnormalize.pkl (sha256 checked against its card) converted to {plan['obs_norm']}")


def _submit(args) -> int:
    from robust_rl.leaderboard.submit import submit

    stats_dir = Path(args.work_dir) / "zoo-stats" if args.work_dir else None
    plan = resolve_submission(args.model, env=args.env, algo=args.algo, name=args.name, obs_norm=args.obs_norm,
                              stats_dir=stats_dir)
    prev_action = args.prev_action
    if plan["zoo"] is not None and not prev_action:  # a shipped memory agent: its card says prev_action: true
        from robust_rl.agents.folders import says_prev_action

        prev_action = says_prev_action(plan["model"])
    if args.dry_run:
        from robust_rl.io import sha256_file

        model = plan["model"]
        digest = sha256_file(model)[:12] + "…" if model.is_file() else "(no such file)"
        if model.is_absolute() and model.is_relative_to(Path.cwd()):
            model = model.relative_to(Path.cwd())
        stats = ("none" if plan["obs_norm"] is None else
                 f"{plan['obs_norm']} (converted from zoo:{plan['zoo']}/vecnormalize.pkl when submitted)"
                 if plan["convert"] else str(plan["obs_norm"]))
        memory = ", memory (prev_action)" if prev_action else ""
        print(f"would submit {model} (sha256 {digest}) as {plan['name']!r}: env {plan['env']}, algo {plan['algo']}, "
              f"threat {args.threat}, {'quick' if args.quick else 'full'}{memory}; observation statistics: {stats}")
        return 0
    if plan["convert"] is not None:
        _convert_zoo_stats(plan)
    path = submit(plan["model"], env_id=plan["env"], algo=plan["algo"], name=plan["name"], obs_norm=plan["obs_norm"],
                  threat=args.threat, quick=args.quick, out=args.out, backend=args.backend, workers=args.workers,
                  work_dir=args.work_dir, progress=not args.no_progress, provenance=args.provenance,
                  allow_dirty=args.allow_dirty, prev_action=prev_action)
    import json

    e = json.loads(path.read_text())  # submit validated it against the threat file it ran under
    tag = " (quick: not ranked)" if e["quick"] else " (dirty tree: not ranked)" if e.get("dirty") is True else ""
    print(f"{e['track']}/{e['name']}{tag}: clean {e['clean']['mean']:.1f}, robust AUC {e['robust_auc']['mean']:.3f} "
          f"[{e['robust_auc']['ci95'][0]:.3f}, {e['robust_auc']['ci95'][1]:.3f}], {len(e['flags'])} flag(s) -> {path}")
    return 0


def _verify(args) -> int:
    from robust_rl.errors import short
    from robust_rl.leaderboard.entry import load_entry
    from robust_rl.leaderboard.submit import verify

    for flag, given in (("--model", args.model), ("--obs-norm", args.obs_norm)):
        if given is not None and not Path(given).is_file():
            what = "a folder" if Path(given).is_dir() else "not a file"
            raise UserError(f"{flag} {short(given)} is {what}; pass the submitted "
                            f"{'.zip' if flag == '--model' else '.npz'} file itself")
    if args.check_only:
        e = load_entry(args.entry)
        print(f"{args.entry}: valid ({e['track']}/{e['name']})")
        return 0
    from robust_rl.leaderboard.entry import read_entry

    e = read_entry(args.entry)  # verify checks it against the threat model it records, not the file as it is now
    recorded = e.get("submission") if isinstance(e.get("submission"), dict) else {}
    model = args.model or recorded.get("model")
    obs_norm = args.obs_norm or recorded.get("obs_norm")
    if not model:
        raise UserError(f"{args.entry} records no model path; pass --model MODEL.zip")
    for flag, given in (("--model", model), ("--obs-norm", obs_norm)):  # the paths the entry recorded, too
        if given is not None and (not isinstance(given, str) or not Path(given).is_file()):
            raise UserError(f"{args.entry} records {flag[2:]} {short(given)}, which is not a file here; pass "
                            f"{flag} with the submitted file")
    from robust_rl.leaderboard.reproduce import format_reproduction

    res = verify(args.entry, model=model, obs_norm=obs_norm, backend=args.backend, workers=args.workers,
                 progress=not args.no_progress)
    print(format_reproduction(res, str(args.entry)))
    return 0 if res["ok"] else 1


def _build(args) -> int:
    from robust_rl.leaderboard.site import build_site

    index = build_site(args.root, args.out)
    print(f"site: {index} (open it in a browser; works from file://)")
    return 0


def _list(args) -> int:
    from robust_rl.leaderboard.entry import find_entries
    from robust_rl.leaderboard.site import markdown_tables

    found = find_entries(Path(args.root))
    if not found:
        print(f"no entries under {args.root}")
        return 0
    entries = [e for _, e in found]
    if args.markdown:
        print(markdown_tables(entries))
        return 0
    from collections import defaultdict

    from robust_rl.cli._common import console
    from robust_rl.leaderboard.cross_threat import budget_symbol
    from robust_rl.leaderboard.grid_check import grid_separation, separation_notes
    from robust_rl.leaderboard.site import QUICK_TITLE, split_quick, track_rows

    by_track: dict[str, list] = defaultdict(list)
    for e in entries:
        by_track[e["track"]].append(e)
    separation = grid_separation(entries)
    for track in sorted(by_track):  # the --markdown tables, fitted to the terminal (agent names never cut)
        rows = track_rows(by_track[track])
        budgets = sorted({w["budget"] for r in rows for w in r["worst"]})
        full, quick = split_quick(rows)
        for title, group in ((track, full), (f"{track}: {QUICK_TITLE}", quick)):  # quick entries apart, after
            if group:
                console().print(_board_table(title, group, budgets, budget_symbol(by_track[track][0])))
        for note in separation_notes(separation, track):  # grid budgets that rank nothing on this track
            print(f"  grid: {note}")
    return 0


def _board_table(title: str, rows: list[dict], budgets: list[float], symbol: str = "B"):
    """One table of ``leaderboard list``: a track's full entries, or (apart) its quick ones; ``symbol`` names the
    budgets (α on a kind track)."""
    from robust_rl.cli._tables import fit_table

    worst = [{w["budget"]: w["text"] for w in r["worst"]} for r in rows]
    columns = [("rank", [r["unranked"] if r["rank"] is None else str(r["rank"]) for r in rows]),
               ("agent", [r["label"] for r in rows], "whole"),
               ("algo", [r["algo"] for r in rows]),
               ("clean", [r["clean_text"] for r in rows]),
               ("robust AUC [95% CI]", [f"{r['auc_text']} {r['auc_ci']}" for r in rows]),
               *[(f"worst {symbol}={b:g}", [w.get(b, "–") for w in worst]) for b in budgets],
               ("flags", [r["flags"] or "—" for r in rows])]
    table, cells = fit_table(title, "", columns, more="--markdown",
                             optional=("flags", *[f"worst {symbol}={b:g}" for b in reversed(budgets)], "algo"))
    for row in zip(*cells):
        table.add_row(*row)
    return table


def _convert(args) -> int:
    from robust_rl.security.safe_stats import convert_stats

    out = convert_stats(args.pkl, args.out)
    print(f"wrote {out}")
    return 0
