"""The comparison navigators of the paper's Tables I and II, behind the same registry.

Importing this package registers ``random``, ``baseline``, ``embclip``, ``hoz``, ``lstde`` and
``akgvp-released`` (see ``docs/navigators.md``). SP, SAVN, EOTP, ORG, ORG+TPN and VTNet are not
implemented: they appear in the tables only as the paper's reported numbers.
"""

from . import embclip, hoz, lstde, uniform, zhu

__all__ = ["embclip", "hoz", "lstde", "uniform", "zhu"]
