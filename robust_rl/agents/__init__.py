"""Victims (adapters over SB3 models), the NAF double-Q learner, and the zoo of shipped agents."""

from robust_rl.agents.folders import AgentFolder, inspect_agent, safe_yaml_load
from robust_rl.agents.loading import guess_algo, load_agent
from robust_rl.agents.registry import ALGO_NAMES, algo_class, canonical_algo
from robust_rl.agents.safe_load import load_untrusted
from robust_rl.agents.safe_stats import convert_stats
from robust_rl.agents.victims import CriticVictim, GaussianPolicyVictim, NAFVictim, Victim

__all__ = ["ALGO_NAMES", "AgentFolder", "CriticVictim", "GaussianPolicyVictim", "NAFVictim", "Victim", "algo_class",
           "canonical_algo", "convert_stats", "guess_algo", "inspect_agent", "load_agent", "load_untrusted",
           "safe_yaml_load"]
