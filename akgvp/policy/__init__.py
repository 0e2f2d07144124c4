"""Navigators: one interface (observations + recurrent state -> logits, value), one registry."""

from .base import (
    InputDims,
    Navigator,
    NavigatorOptions,
    NavOutput,
    Obs,
    create_navigator,
    navigator_names,
    register_navigator,
)

__all__ = ["InputDims", "NavOutput", "Navigator", "NavigatorOptions", "Obs", "create_navigator", "navigator_names", "register_navigator"]
