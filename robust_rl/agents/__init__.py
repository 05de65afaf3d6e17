"""Victims: adapters over SB3 models, loading them from zips, run folders and the zoo of shipped agents."""

from robust_rl.agents.folders import AgentFolder, inspect_agent, safe_yaml_load
from robust_rl.agents.loading import guess_algo, load_agent
from robust_rl.agents.registry import ALGO_NAMES, algo_class, canonical_algo
from robust_rl.agents.victims import CriticVictim, GaussianPolicyVictim, NAFVictim, Victim

__all__ = ["ALGO_NAMES", "AgentFolder", "CriticVictim", "GaussianPolicyVictim", "NAFVictim", "Victim", "algo_class",
           "canonical_algo", "guess_algo", "inspect_agent", "load_agent", "safe_yaml_load"]


def __getattr__(name):  # the safe loader moved to robust_rl.security; its old name still works
    if name in ("convert_stats", "load_untrusted"):
        import robust_rl.security as security

        return getattr(security, name)
    raise AttributeError(name)
