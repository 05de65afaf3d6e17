"""The robustness leaderboard: the versioned protocol, entry files and their schema, the static site."""

from robust_rl.leaderboard.entry import (
    DEFAULT_ROOT,
    SCHEMA_FILE,
    find_entries,
    load_entry,
    ranked,
    validate_entry,
    write_entry,
)
from robust_rl.leaderboard.normalise import constants, normalise
from robust_rl.leaderboard.protocol import PROTOCOL_VERSION, assemble_entry, protocol_seeds, track_name
from robust_rl.leaderboard.site import build_site

__all__ = ["DEFAULT_ROOT", "PROTOCOL_VERSION", "SCHEMA_FILE", "assemble_entry", "build_site", "constants",
           "find_entries", "load_entry", "normalise", "protocol_seeds", "ranked", "track_name", "validate_entry",
           "write_entry"]
