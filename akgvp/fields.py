"""Field types shared by the specs, the RunConfig, every options model and the command line.

A number is a number: YAML's ``true`` is not 1 and ``"1e-4"`` (YAML 1.1 reads it as text) is
not 0.0001, so every integer field is :data:`Int` (strict: no bool, text or float) and every
real-valued field is :data:`Float` (an int or a float, never a bool or text, always finite).
:func:`arg` turns the same types into ``argparse`` types, so ``--seed -1`` is refused with the
rule the spec applies to ``seeds: [-1]``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Annotated, Any

from pydantic import AfterValidator, AllowInfNan, Field, Strict, TypeAdapter, ValidationError

from .errors import expected

#: An integer field: refuses booleans, text and floats (``total_steps: true`` is not 1).
Int = Annotated[int, Strict()]
#: A real-valued field: an int or a float, finite; refuses booleans and text (``lr: true`` is not 1.0).
Float = Annotated[float, Strict(), AllowInfNan(False)]
#: A seed numpy's and torch's generators both take: an integer 0 ... 2**32 - 1.
Seed = Annotated[Int, Field(ge=0, le=2**32 - 1)]
#: A count of at least one (steps, workers, threads, batch sizes).
Positive = Annotated[Int, Field(ge=1)]
#: An index or count that may be 0 (episode indices, GPU numbers).
Index = Annotated[Int, Field(ge=0)]
#: A moment as seconds since 1970 (``date +%s``): 0 ... year 9999 (``datetime`` takes no later).
Epoch = Annotated[Float, Field(ge=0, le=253402300799)]
#: A real number > 0 (learning rates, distances).
PositiveFloat = Annotated[Float, Field(gt=0)]


def _known_profile(name: str) -> str:
    from .profiles import PROFILES

    if name not in PROFILES:
        raise ValueError(f"one of {sorted(PROFILES)}")
    return name


#: The name of a profile of :data:`akgvp.profiles.PROFILES` (tiny | demo | paper-size | paper).
ProfileName = Annotated[str, AfterValidator(_known_profile)]


def arg(kind: Any) -> Callable[[str], Any]:
    """An ``argparse`` ``type=`` that parses the text as :data:`Int` or :data:`Float` and checks
    ``kind``'s rules (``arg(Seed)``, ``arg(Positive)``); a value that breaks them is a usage
    error (exit 2) saying what was expected."""
    adapter = TypeAdapter(kind)
    number = float if _base(kind) is float else int

    def parse(text: str):
        try:
            value = number(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'a number' if number is float else 'an integer'}, got {text!r}") from None
        try:
            return adapter.validate_python(value)
        except ValidationError as e:
            words = expected(e.errors()[0])
            if number is int:
                words = words.replace("a number", "an integer")
            raise argparse.ArgumentTypeError(f"expected {words}, got {text!r}") from None

    parse.__name__ = f"{number.__name__} value"
    return parse


def _base(kind: Any) -> type:
    while hasattr(kind, "__origin__") and hasattr(kind, "__metadata__"):
        kind = kind.__origin__
    return kind
