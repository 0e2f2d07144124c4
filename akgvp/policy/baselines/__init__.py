"""The comparison navigators of the paper's Tables I and II, behind the same registry.

Importing this package registers ``random``, ``baseline``, ``embclip``, ``hoz``, ``lstde``,
``akgvp-released`` and the diagnostics ``random-walk-gated`` and ``shortest-path-gated`` (see
``docs/navigators.md``). SP, SAVN, EOTP, ORG, ORG+TPN and VTNet are not
implemented: they appear in the tables only as the paper's reported numbers.
"""

from . import ceiling, embclip, hoz, lstde, uniform, zhu

__all__ = ["ceiling", "embclip", "hoz", "lstde", "uniform", "zhu"]
