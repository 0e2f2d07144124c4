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


def expected(err: dict) -> str:
    """What a pydantic error dict's rule asks for, in this project's words (the "expected" slot
    of :class:`~akgvp.errors.InputError`): ``"an integer (true/false is not a number)"``, not
    ``"Input should be a valid integer"``."""
    kind, ctx, got = err.get("type", ""), err.get("ctx") or {}, err.get("input")
    flag = " (true/false is not a number)" if isinstance(got, bool) else ""
    if kind == "float_type" and isinstance(got, str):
        flag = " (YAML reads 1e-4 as text: write 1.0e-4)" if _is_float(got) else " (not text)"
    words = {
        "int_type": f"an integer{flag}", "int_from_float": "an integer", "float_type": f"a number{flag}",
        "finite_number": "a finite number", "bool_type": "true or false", "bool_parsing": "true or false",
        "string_type": "text", "dict_type": "a mapping (key: value)", "list_type": "a list",
        "tuple_type": "a list", "missing": "a value (this field is required)",
        "greater_than_equal": f"a number greater than or equal to {ctx.get('ge')}",
        "greater_than": f"a number greater than {ctx.get('gt')}",
        "less_than_equal": f"a number less than or equal to {ctx.get('le')}",
        "less_than": f"a number less than {ctx.get('lt')}",
        "literal_error": f"one of {ctx.get('expected')}",
        "string_pattern_mismatch": f"text matching {ctx.get('pattern')}",
        "string_too_short": f"text of at least {ctx.get('min_length')} character(s)",
        "too_short": f"at least {ctx.get('min_length')} item(s)",
        "too_long": f"at most {ctx.get('max_length')} item(s)",
    }
    if kind in words:
        return words[kind]
    msg = str(err.get("msg", ""))
    return msg.removeprefix("Value error, ").removeprefix("Input should be ")


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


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
