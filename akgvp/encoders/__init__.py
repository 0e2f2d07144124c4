"""Aligned encoders (paper III-A) and the feature store they fill.

``create_encoder(name, weights, scale)`` builds one by its spec name (:mod:`.registry`);
``store.FeatureStore`` reads the per-scene features that ``akgvp features build`` writes.
Attributes load lazily, so importing ``akgvp.encoders.cli`` (for ``akgvp --help``) pulls in no torch.
"""

from __future__ import annotations

import importlib

__all__ = ["ENCODERS", "INWORLD", "RANDOM_INIT", "Encoder", "create_encoder", "encoder_names", "encoder_tag"]


def __getattr__(name: str):
    if name in __all__:
        return getattr(importlib.import_module(".registry", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
