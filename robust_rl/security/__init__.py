"""The untrusted-file boundary: strangers' models and statistics read without unpickling, in a resource-limited
child process."""

from robust_rl.security.safe_load import load_untrusted
from robust_rl.security.safe_stats import convert_stats, read_obs_stats

__all__ = ["convert_stats", "load_untrusted", "read_obs_stats"]
