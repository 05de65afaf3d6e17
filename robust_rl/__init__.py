"""robust_rl: action-space adversarial attacks on deep-RL agents, and training agents that resist them.

This top-level module stays import-light (no torch): the env servers that hold Box2D simulators import
``robust_rl.envs`` in small torch-free processes.
"""

__version__ = "0.1.0"
