"""Statistics: aggregates with seeded bootstrap intervals, the tidy episode table's cell statistics, and
comparisons across agents (probability of improvement, performance profiles)."""

from robust_rl.stats.aggregate import as_float_array, bootstrap_ci, iqm, iqr, summarize
from robust_rl.stats.tables import (
    CELL_KEYS,
    LAS_KEYS,
    MAS_PARTNER_KEYS,
    ROW_ID_COLUMNS,
    SPENT_COLUMNS,
    cell_table,
    las_minus_mas,
    mass_shares,
    paired_differences,
)

__all__ = ["CELL_KEYS", "LAS_KEYS", "MAS_PARTNER_KEYS", "ROW_ID_COLUMNS", "SPENT_COLUMNS", "as_float_array",
           "bootstrap_ci", "cell_table", "iqm", "iqr", "las_minus_mas", "mass_shares", "paired_differences",
           "summarize"]
