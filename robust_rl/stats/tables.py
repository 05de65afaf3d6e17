"""Statistics of the harness's tidy episode table (one row per evaluated episode).

Frame functions take the table with (at least) these columns:
``agent``, ``env_id`` (str); ``attack`` (str: "none", "random", "mas", "las"); ``spatial`` (str: "l1" /
"l2" / "linf", "" for "none"); ``temporal`` (str: "l1" / "l2" for LAS, "" otherwise); ``budget`` (float:
window budget B of the grid cell, 0 for "none"); ``horizon`` (int: window length H, 0 for "none");
``step_budget`` (float: per-step budget b used by MAS / random, e.g. B / H); ``seed`` (int: episode seed —
every attack uses the same seed list, so rows pair across attacks on (agent, env_id, seed)); ``return``
(float); ``length`` (int); ``spent_l1`` = sum_t ||delta_t||_1; ``spent_l2`` = sqrt(sum_t ||delta_t||_2^2);
``clip_loss`` (float); ``mass_0 .. mass_{d-1}``: per-dimension attack mass sum_t |delta_{t,i}|.

Empty strings mean "not applicable". A CSV round-trip turns them into NaN, which these functions reject;
read such files with ``pd.read_csv(path, keep_default_na=False)``. Every frame function raises
``ValueError`` naming the offending column / value for missing columns, NaNs and empty frames, and returns
rows sorted by its key columns.

Bootstrap intervals are percentile intervals over i.i.d. resamples of episodes, computed by
``scipy.stats.bootstrap`` (method "percentile") from ``np.random.default_rng(seed)``; comparisons across
agents (probability of improvement, performance profiles) are in :mod:`robust_rl.stats.profiles`. Frame
functions reseed per cell with the same ``seed``, so a cell's interval does not depend on which other cells
are in the table.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from robust_rl.errors import UserError
from robust_rl.stats.aggregate import bootstrap_ci, summarize

__all__ = ["CELL_KEYS", "LAS_KEYS", "MAS_PARTNER_KEYS", "ROW_ID_COLUMNS", "SPENT_COLUMNS", "cell_table",
           "las_minus_mas", "mass_shares", "paired_differences"]

CELL_KEYS: tuple[str, ...] = (
    "agent", "env_id", "attack", "spatial", "temporal", "budget", "horizon", "step_budget")
SPENT_COLUMNS: tuple[str, ...] = ("spent_l1", "spent_l2", "clip_loss", "length")
LAS_KEYS: tuple[str, ...] = ("agent", "env_id", "spatial", "temporal", "budget", "horizon")
MAS_PARTNER_KEYS: tuple[str, ...] = ("agent", "env_id", "spatial", "budget", "horizon")
ROW_ID_COLUMNS: tuple[str, ...] = (*CELL_KEYS, "seed")
_MASS_RE = re.compile(r"^mass_(\d+)$")



# ----------------------------------------------------------------------------------------- frame checks


def _check_frame(df: Any, columns: Sequence[str], name: str = "df") -> None:
    """ValueError unless ``df`` is a non-empty DataFrame holding ``columns`` without NaN."""
    if not isinstance(df, pd.DataFrame):
        raise TypeError(f"{name} must be a pandas DataFrame, got {type(df).__name__}")
    if len(df) == 0:
        raise UserError(f"{name} is empty (0 rows): pass the evaluation table, one row per episode")
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise UserError(
            f"{name} is missing column(s) {missing} (it has {list(df.columns)}); add them — see the "
            "robust_rl.stats module docstring for the episode-table schema"
        )
    for c in columns:
        isna = df[c].isna().to_numpy()
        if isna.any():
            where = df.index[isna].tolist()[0]
            if pd.api.types.is_numeric_dtype(df[c]):
                fix = "drop or re-evaluate those episodes (for every attack, so seeds still pair)"
            else:
                fix = (
                    "use '' for 'not applicable'; if the table came from CSV, read it with "
                    f"pd.read_csv(..., keep_default_na=False) or set df[{c!r}] = df[{c!r}].fillna('')"
                )
            n_bad = int(isna.sum())
            raise UserError(f"{name}[{c!r}] has {n_bad} NaN value(s) (first at index {where!r}): {fix}")


def _check_numeric(df: pd.DataFrame, columns: Sequence[str], name: str = "df") -> None:
    for c in columns:
        if not (pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])):
            raise UserError(f"{name}[{c!r}] must be numeric, got dtype {df[c].dtype}; use pd.to_numeric")


def _sorted_list(values: set[Any], limit: int = 10) -> str:
    try:
        items = sorted(values)
    except TypeError:
        items = sorted(values, key=repr)
    more = f" ... ({len(items) - limit} more)" if len(items) > limit else ""
    return f"{items[:limit]}{more}"


def _key_set(df: pd.DataFrame, on: list[str]) -> set[Any]:
    if len(on) == 1:
        return set(df[on[0]].tolist())
    return set(df[on].itertuples(index=False, name=None))


# ----------------------------------------------------------------------------------------- frame statistics


def paired_differences(
    attacked: pd.DataFrame, nominal: pd.DataFrame, *, on: Sequence[str] = ("seed",), value: str = "return"
) -> np.ndarray:
    """Paired differences ``attacked[value] - nominal[value]`` aligned on the key columns ``on``.

    Both frames must hold each key once and the same set of keys (ValueError otherwise, naming the
    duplicated / missing keys). Row order does not matter. Returns a float array ``(n_keys,)`` ordered by
    ascending key.
    """
    on = list(on)
    for name, frame in (("attacked", attacked), ("nominal", nominal)):
        _check_frame(frame, [*on, value], name)
        _check_numeric(frame, [value], name)
        dup = frame.duplicated(on, keep=False).to_numpy()
        if dup.any():
            keys = _sorted_list(_key_set(frame[dup], on))
            raise UserError(
                f"{name} has duplicate key(s) on {on}: {keys}; each key must appear once "
                "(pass one cell's rows, or add the distinguishing column to `on`)"
            )
    a_keys, n_keys = _key_set(attacked, on), _key_set(nominal, on)
    if a_keys != n_keys:
        parts = []
        if a_keys - n_keys:
            parts.append(f"missing from nominal: {_sorted_list(a_keys - n_keys)}")
        if n_keys - a_keys:
            parts.append(f"missing from attacked: {_sorted_list(n_keys - a_keys)}")
        raise UserError(
            f"attacked and nominal must hold the same {on} keys; " + "; ".join(parts)
            + " — evaluate every attack on the same seed list"
        )
    att = attacked.set_index(on)[value].sort_index(kind="mergesort")
    nom = nominal.set_index(on)[value].reindex(att.index)
    return att.to_numpy(dtype=float) - nom.to_numpy(dtype=float)


def cell_table(
    df: pd.DataFrame,
    *,
    keys: Sequence[str] = CELL_KEYS,
    value: str = "return",
    baseline: str | None = "none",
    extra_means: Sequence[str] = SPENT_COLUMNS,
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> pd.DataFrame:
    """One row per grid cell (unique ``keys``) summarising ``value``, with the paired degradation.

    Columns, in order: ``keys``; the :func:`summarize` fields of ``value`` (``n, mean, std, median, q25, q75,
    iqr, iqm, ci_low, ci_high``); when ``baseline`` is not None, ``nominal_mean`` (mean of the baseline rows
    of the same (agent, env_id)), ``degradation_mean`` (mean of the paired differences cell − baseline on
    ``seed``; negative = the attack lowers ``value``), ``degradation_ci_low`` / ``degradation_ci_high``
    (bootstrap over those differences) and ``relative_degradation = degradation_mean / |nominal_mean|``
    (NaN when ``nominal_mean == 0``, where a relative change is undefined); then ``<c>_mean`` for every ``c``
    in ``extra_means`` (default spent_l1, spent_l2, clip_loss, length). The baseline cell pairs with itself:
    degradation 0, interval (0, 0).

    ``baseline=None`` skips the degradation columns. Otherwise every (agent, env_id) needs baseline rows
    (``attack == baseline``) holding each seed once and exactly the seeds of each of its cells
    (ValueError naming the cell and seeds otherwise). Rows are sorted by ``keys``.
    """
    keys, extra = list(keys), list(extra_means)
    pairing = ["agent", "env_id", "attack", "seed"] if baseline is not None else []
    _check_frame(df, list(dict.fromkeys([*keys, value, *extra, *pairing])))
    _check_numeric(df, [value, *extra])
    base_groups: dict[tuple[Any, ...], pd.DataFrame] = {}
    if baseline is not None:
        absent = [k for k in ("agent", "env_id", "attack") if k not in keys]
        if absent:
            raise UserError(f"keys must include {absent} to pair cells with the baseline (or baseline=None)")
        base_groups = dict(iter(df[df["attack"] == baseline].groupby(["agent", "env_id"], sort=True)))
    records: list[dict[str, Any]] = []
    for key, group in df.groupby(keys, sort=True):
        cell: dict[str, Any] = dict(zip(keys, key, strict=True))
        rec = dict(cell)
        rec.update(summarize(group[value].to_numpy(float), n_boot=n_boot, confidence=confidence, seed=seed))
        if baseline is not None:
            pair = (rec["agent"], rec["env_id"])
            if pair not in base_groups:
                raise UserError(
                    f"no baseline rows (attack == {baseline!r}) for agent={pair[0]!r}, env_id={pair[1]!r}: "
                    "evaluate the baseline on the same seeds, or pass baseline=None"
                )
            nominal = base_groups[pair]
            try:
                diffs = paired_differences(group, nominal, on=("seed",), value=value)
            except UserError as e:
                raise UserError(f"cell {cell!r}: pairing with the {baseline!r} rows failed: {e}") from e
            nominal_mean = float(nominal[value].mean())
            degradation = float(diffs.mean())
            low, high = bootstrap_ci(diffs, np.mean, n_boot=n_boot, confidence=confidence, seed=seed)
            rec.update(
                nominal_mean=nominal_mean,
                degradation_mean=degradation,
                degradation_ci_low=float(low),
                degradation_ci_high=float(high),
                relative_degradation=degradation / abs(nominal_mean) if nominal_mean != 0 else float("nan"),
            )
        for c in extra:
            rec[f"{c}_mean"] = float(group[c].mean())
        records.append(rec)
    return pd.DataFrame.from_records(records).sort_values(keys, kind="mergesort").reset_index(drop=True)


def las_minus_mas(
    df: pd.DataFrame,
    *,
    value: str = "return",
    las: str = "las",
    mas: str = "mas",
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> pd.DataFrame:
    """Ablation LAS − MAS: paired differences of ``value`` between LAS and the matching MAS cell.

    For each LAS cell (``LAS_KEYS`` = agent, env_id, spatial, temporal, budget, horizon), the MAS partner is
    the MAS rows with the same ``MAS_PARTNER_KEYS`` (agent, env_id, spatial, budget, horizon); rows pair on
    ``seed``. Columns: ``LAS_KEYS``, ``n``, ``las_mean``, ``mas_mean``, ``diff_mean`` (mean of LAS − MAS;
    negative means LAS degrades more), ``ci_low`` / ``ci_high`` (bootstrap of that mean). Sorted by
    ``LAS_KEYS``.

    A LAS cell without a MAS partner is skipped, not an error: its keys are listed in
    ``result.attrs["skipped"]`` and a ``UserWarning`` names them. Keys match exactly, so budgets must be the
    same floats in LAS and MAS rows. A partner with other seeds, or duplicate seeds (e.g. two step_budgets
    for one (budget, horizon)), raises ValueError. No LAS rows -> an empty frame with these columns.
    """
    _check_frame(df, list(dict.fromkeys([*LAS_KEYS, "attack", "seed", value])))
    _check_numeric(df, [value])
    partners = dict(iter(df[df["attack"] == mas].groupby(list(MAS_PARTNER_KEYS), sort=True)))
    records: list[dict[str, Any]] = []
    skipped: list[dict[str, Any]] = []
    for key, group in df[df["attack"] == las].groupby(list(LAS_KEYS), sort=True):
        rec: dict[str, Any] = dict(zip(LAS_KEYS, key, strict=True))
        partner = partners.get(tuple(rec[k] for k in MAS_PARTNER_KEYS))
        if partner is None:
            skipped.append(rec)
            continue
        try:
            diffs = paired_differences(group, partner, on=("seed",), value=value)
        except UserError as e:
            raise UserError(f"LAS cell {rec!r}: pairing with its {mas!r} partner failed: {e}") from e
        low, high = bootstrap_ci(diffs, np.mean, n_boot=n_boot, confidence=confidence, seed=seed)
        rec.update(
            n=int(diffs.size),
            las_mean=float(group[value].mean()),
            mas_mean=float(partner[value].mean()),
            diff_mean=float(diffs.mean()),
            ci_low=float(low),
            ci_high=float(high),
        )
        records.append(rec)
    columns = [*LAS_KEYS, "n", "las_mean", "mas_mean", "diff_mean", "ci_low", "ci_high"]
    out = pd.DataFrame.from_records(records, columns=columns)
    out = out.sort_values(list(LAS_KEYS), kind="mergesort").reset_index(drop=True)
    out.attrs["skipped"] = skipped
    if skipped:
        warnings.warn(
            f"las_minus_mas skipped {len(skipped)} LAS cell(s) with no {mas!r} partner: {skipped}",
            UserWarning,
            stacklevel=2,
        )
    return out


def _mass_columns(df: pd.DataFrame) -> list[str]:
    found = {int(m.group(1)): c for c in map(str, df.columns) if (m := _MASS_RE.match(c))}
    if not found:
        raise UserError("df has no mass_<i> columns: record per-dimension attack mass as mass_0, mass_1, ..")
    if sorted(found) != list(range(len(found))):
        gaps = sorted(set(range(max(found) + 1)) - set(found))
        raise UserError(f"mass columns must be mass_0 .. mass_{{d-1}} without gaps; missing mass_{gaps}")
    return [found[i] for i in range(len(found))]


def mass_shares(df: pd.DataFrame, *, id_columns: Sequence[str] = ROW_ID_COLUMNS) -> pd.DataFrame:
    """Per episode, the attack mass per action dimension normalised to sum to 1.

    Reads ``mass_0 .. mass_{d-1}`` (non-negative, no NaN). Returns a frame with ``df``'s index and row order
    (so it aligns with ``df``): the ``id_columns`` that ``df`` has, ``mass_total`` (sum over dimensions) and
    ``share_0 .. share_{d-1}`` = ``mass_i / mass_total``. Rows with ``mass_total == 0`` (no attack, e.g.
    attack "none") get NaN shares: their split across dimensions is undefined, and NaN keeps them out of
    NaN-aware means (``DataFrame.mean`` skips them) instead of counting as zero.
    """
    _check_frame(df, [])
    cols = _mass_columns(df)
    _check_frame(df, cols)
    _check_numeric(df, cols)
    mass = df[cols].to_numpy(dtype=float)
    if (mass < 0).any():
        row = df.index[(mass < 0).any(axis=1)].tolist()[0]
        raise UserError(f"mass columns must be >= 0 (sums of |delta|); negative value in row {row!r}")
    total = mass.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        shares = np.where(total[:, None] > 0, mass / total[:, None], np.nan)
    ids = df[[c for c in id_columns if c in df.columns]]
    share_frame = pd.DataFrame(shares, index=df.index, columns=[f"share_{i}" for i in range(len(cols))])
    return pd.concat([ids, pd.Series(total, index=df.index, name="mass_total"), share_frame], axis=1)
