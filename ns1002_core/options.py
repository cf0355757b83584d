"""Typed plugin options: declared as attrs fields, built from a spec (``ns1002 plugins
--details`` describes them, :mod:`ns1002_core.tools.cli`).

A plugin declares its options as an attrs class whose fields are made with :func:`option`::

    @attrs.frozen
    class Options:
        min_distance_m: float = option(0.05, unit="m", doc="Drop steps shorter than this.",
                                       validator=attrs.validators.ge(0))

Values in a spec are numbers in the option's unit, or strings with a unit (``"5 cm"``)
that are converted to it; a string in an incompatible unit is an error. A number that is
not finite (TOML ``nan``, ``inf``, or ``"1e999 deg"``) is an error too, unless the option
opts in with ``option(..., finite=False)``.
"""

from __future__ import annotations

import difflib
import math
import types
import typing
from collections.abc import Mapping
from typing import Any

import attrs

_MISSING = attrs.NOTHING


def option(default: Any = _MISSING, *, doc: str, unit: str = "", validator=None,
           factory=None, finite: bool = True) -> Any:
    """An attrs field that documents itself: ``doc`` is its meaning, ``unit`` its SI unit;
    ``finite=False`` lets a spec give NaN or infinity (e.g. "no limit")."""
    meta = {"doc": doc, "unit": unit, "finite": finite}
    if factory is not None:
        return attrs.field(factory=factory, validator=validator, metadata=meta)
    return attrs.field(default=default, validator=validator, metadata=meta)


def rule(ok: typing.Callable[[Any], bool], must: str, fix: str) -> Any:
    """An attrs validator that says what a value must be and how to fix it (the fix rides as
    the error's second argument, which :func:`build_options` uses)."""
    def check(_instance: Any, _attribute: Any, value: Any) -> None:
        if not ok(value):
            raise ValueError(f"must be {must}, got {value!r}", fix)
    return check


def type_name(tp: Any) -> str:
    """An annotation as a user reads it (``float | None``, ``tuple[float, float, float]``)."""
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def closest(name: str, candidates: typing.Iterable[str]) -> str:
    """A 'did you mean' hint, or the list of valid names when nothing is close."""
    candidates = sorted(candidates)
    near = difflib.get_close_matches(name, candidates, n=3, cutoff=0.5)
    if near:
        return "did you mean " + " or ".join(repr(n) for n in near) + "?"
    return "valid names: " + (", ".join(candidates) if candidates else "(none)")


class OptionProblem(Exception):
    def __init__(self, key: str, message: str, fix: str):
        super().__init__(message)
        self.key, self.message, self.fix = key, message, fix


_ureg = None


def _convert_unit(value: str, unit: str) -> float:
    global _ureg
    import pint  # heavy: only when a spec writes a quantity with its unit

    if _ureg is None:
        _ureg = pint.UnitRegistry()
    try:
        q = _ureg.Quantity(value)
        return float(q.to(unit).magnitude if unit else q.m_as(""))
    except pint.errors.DimensionalityError as exc:
        raise ValueError(f"{value!r} is not convertible to {unit or 'a plain number'} "
                         f"({exc.dim1} vs {exc.dim2})") from None
    except Exception as exc:  # pint raises many types for garbage text
        raise ValueError(f"cannot read {value!r} as a quantity ({exc})") from None


_PLAIN = {bool: "true or false", int: "an integer", str: "a string"}


def _coerce(value: Any, tp: Any, unit: str) -> Any:
    """Check ``value`` against the annotation ``tp``; return it converted, or raise ValueError."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        errors = []
        for arm in typing.get_args(tp):
            if arm is type(None):
                if value is None:
                    return None
                continue
            try:
                return _coerce(value, arm, unit)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError(" or ".join(errors))
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ValueError(f"must be one of {', '.join(repr(c) for c in choices)}, "
                             f"got {value!r}")
        return value
    if origin in (tuple, list):
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ValueError(f"must be a list, got {type(value).__name__} {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis and len(args) != len(value):
            raise ValueError(f"must be a list of {len(args)} values, got {len(value)}")
        item_types = args[:1] if (origin is list or (args and args[-1] is Ellipsis)) else args
        items = [_coerce(v, item_types[0] if len(item_types) == 1 else item_types[i], unit)
                 for i, v in enumerate(value)] if item_types else list(value)
        return tuple(items) if origin is tuple else items
    if tp is float:
        if isinstance(value, str):
            return _convert_unit(value, unit)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"must be a number{f' in {unit}' if unit else ''}, got {value!r}")
        return float(value)
    if tp in _PLAIN:  # TOML's bool is not an int here, though Python's is
        if not isinstance(value, tp) or (tp is int and isinstance(value, bool)):
            raise ValueError(f"must be {_PLAIN[tp]}, got {value!r}")
        return value
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    if isinstance(tp, type) and tp is dict and isinstance(value, Mapping):
        return dict(value)
    raise ValueError(f"must be {type_name(tp)}, got {value!r}")


# --- value checks beyond the type (kept apart from the coercion above) ---------------------

def check_finite(value: Any) -> None:
    """Raise ValueError when ``value`` (a number, or numbers nested in lists, tuples and
    tables) holds NaN or an infinity."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"must be a finite number, got {value!r}")
    if isinstance(value, list | tuple):
        for v in value:
            check_finite(v)
    elif isinstance(value, Mapping):
        for v in value.values():
            check_finite(v)


def validator_message(exc: Exception) -> str:
    """An attrs validator's error as one short sentence: attrs puts the message first and
    then the Attribute, the rule and the value, and ``str`` of that tuple is a long repr."""
    if len(exc.args) > 1 and isinstance(exc.args[0], str):
        return exc.args[0].rstrip(".")
    return str(exc)


def build_options(cls: type | None, values: Mapping[str, Any] | None,
                  key: str = "options") -> tuple[Any, list[OptionProblem]]:
    """Build an options instance from spec values, collecting every problem instead of stopping.

    Returns ``(instance or None, problems)``; each problem carries its full key path.
    """
    values = dict(values or {})
    if cls is None:
        problems = [OptionProblem(f"{key}.{k}", "this plugin takes no options",
                                  "remove it") for k in values]
        return None, problems
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in attrs.fields(cls)}
    problems: list[OptionProblem] = []
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        if name not in fields:
            problems.append(OptionProblem(f"{key}.{name}", "unknown option",
                                          closest(name, fields)))
            continue
        f = fields[name]
        unit = f.metadata.get("unit", "")
        try:
            converted = _coerce(value, hints.get(name, f.type), unit)
            if f.metadata.get("finite", True):
                check_finite(converted)
            if f.validator is not None:
                f.validator(None, f, converted)
        except (ValueError, TypeError) as exc:
            fix = (exc.args[1] if len(exc.args) > 1 and isinstance(exc.args[1], str)  # rule()
                   else f"give a value in {unit}" if unit
                   else f"see `ns1002 plugins --details` for {name}")
            problems.append(OptionProblem(f"{key}.{name}", validator_message(exc), fix))
            continue
        kwargs[name] = converted
    for name, f in fields.items():
        if f.default is _MISSING and name not in values:
            problems.append(OptionProblem(f"{key}.{name}", "missing required option",
                                          f"add `{name} = ...` ({f.metadata.get('doc', '')})"))
    if problems:
        return None, problems
    try:
        return cls(**kwargs), []
    except (ValueError, TypeError) as exc:  # cross-field checks in __attrs_post_init__
        return None, [OptionProblem(key, validator_message(exc), "change the options named "
                                    "above")]
