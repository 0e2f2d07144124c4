"""akgvp: a reproducibility harness for AKGVP (Xu et al., ICRA 2024).

The package mirrors the paper's pipeline; imports flow one way::

    scenes -> envs -> encoders -> graph -> policy -> rl -> harness     (viz beside)
"""

__version__ = "0.1.0"
