"""Parameters: loaded, checked and described, once at the edge.

Every key is ``section.name``; the sections (``sections.py``) hold each field's default, unit,
allowed range and meaning, so ``smaweb params`` and the error messages are generated from one
place. Sources of the default values are in ``docs/parameters.md``. The sections are imported
here so that every caller names them as ``params.Nominal``, ``params.G``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from typing import Any

from .sections import (
    Bound,
    Controller,
    Estimator,
    Excite,
    Experiment,
    G,
    Loop,
    Nominal,
    OpenLoop,
    Params,
    Plant,
    Reference,
)

__all__ = [
    "G",
    "Bound",
    "Controller",
    "Estimator",
    "Excite",
    "Experiment",
    "Loop",
    "Nominal",
    "OpenLoop",
    "Params",
    "Plant",
    "Reference",
    "ParamError",
    "SECTIONS",
    "spec",
    "number",
    "describe_range",
    "with_values",
    "parse_toml",
    "load",
    "to_dict",
    "table",
]


class ParamError(ValueError):
    """A configuration value that is refused; the message names the key, the value and the range."""


SECTIONS = {f.name: f.type for f in dataclasses.fields(Params)}


def _section_fields(section: str) -> dict[str, dataclasses.Field]:
    cls = type(getattr(Params(), section))
    return {f.name: f for f in dataclasses.fields(cls)}


def spec(name: str) -> dict[str, Any]:
    """The metadata of parameter ``section.key``: unit, lo, hi, lo_open, choices, doc."""
    section, _, k = name.partition(".")
    if section not in SECTIONS or k not in _section_fields(section):
        raise ParamError(f"{name}: no such parameter")
    return dict(_section_fields(section)[k].metadata)


def number(x) -> str:
    """A bound or a value as people write it: ``2147483647``, ``0.005``, ``1e-06`` -> ``1e-6``,
    ``1e9`` (integers in full, other numbers to 6 significant digits, short exponents)."""
    if isinstance(x, int):
        return str(x)
    if x == int(x) and abs(x) < 1e6:
        return str(int(x))
    mant, e, exp = f"{x:.6g}".partition("e")
    return mant + (f"e{int(exp)}" if e else "")


def describe_range(f: dataclasses.Field) -> str:
    m = f.metadata
    if m["choices"]:
        return "one of " + ", ".join(repr(c) for c in m["choices"])
    if isinstance(f.default, bool):
        return "true or false"
    lo = "-inf" if m["lo"] is None else number(m["lo"])
    hi = "inf" if m["hi"] is None else number(m["hi"])
    return f"{'(' if m['lo_open'] else '['}{lo}, {hi}]"


def _coerce(name: str, f: dataclasses.Field, value: Any) -> Any:
    """Check one value against its field: type, then range or choices."""
    default, m = f.default, f.metadata
    allowed = describe_range(f)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParamError(f"{name} = {value!r}: wrong type, expected {allowed}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str) or value not in m["choices"]:
            raise ParamError(f"{name} = {value!r}: not allowed, expected {allowed}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(f"{name} = {value!r}: wrong type, expected an integer in {allowed}")
    elif isinstance(value, bool) or not isinstance(value, int | float):
        raise ParamError(f"{name} = {value!r}: wrong type, expected a number in {allowed}")
    if isinstance(value, int) and abs(value) > 2**1023:  # beyond every float: no range holds it
        digits = len(str(abs(value)))
        raise ParamError(
            f"{name} = {str(value)[:12]}... ({digits} digits): too large, allowed {allowed}"
        )
    if not math.isfinite(value):
        raise ParamError(f"{name} = {value!r}: not finite, allowed {allowed}")
    lo, hi = m["lo"], m["hi"]
    below = lo is not None and (value <= lo if m["lo_open"] else value < lo)
    if below or (hi is not None and value > hi):
        raise ParamError(
            f"{name} = {value!r}: out of range, allowed {allowed} {f.metadata['unit']}"
        )
    return type(default)(value)


def parse_value(text: str) -> Any:
    """A --set value as TOML would read it (true, 3, 0.5, "full"); bare words stay strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _check_consistency(p: Params) -> None:
    """Rules that involve more than one key."""
    for sec in ("nominal", "plant"):
        n = getattr(p, sec)
        if not n.mf_c < n.ms_c:
            raise ParamError(f"{sec}.mf_c = {n.mf_c!r} must be below {sec}.ms_c = {n.ms_c!r}")
        if not n.as_c < n.af_c:
            raise ParamError(f"{sec}.as_c = {n.as_c!r} must be below {sec}.af_c = {n.af_c!r}")
        if not n.e_martensite_pa < n.e_austenite_pa:
            raise ParamError(
                f"{sec}.e_martensite_pa = {n.e_martensite_pa!r} must be below "
                f"{sec}.e_austenite_pa = {n.e_austenite_pa!r}"
            )
    c = p.controller
    if c.compensation and c.feedback == "nominal":
        raise ParamError(
            "controller.compensation = true needs controller.feedback = 'active': f3_hat is the "
            "active model's estimate, and the nominal model's states (SFC) never see it"
        )
    if not c.k2 * c.k3 > c.k1:
        raise ParamError(
            f"controller.k1 = {c.k1!r}, k2 = {c.k2!r}, k3 = {c.k3!r}: "
            "s^3 + k3 s^2 + k2 s + k1 is not Hurwitz (needs k2 k3 > k1 and all positive)"
        )
    if not c.guard_on_pct <= c.guard_off_pct:
        raise ParamError(
            f"controller.guard_on_pct = {c.guard_on_pct!r} must be at most "
            f"controller.guard_off_pct = {c.guard_off_pct!r}: the cancellation comes back below "
            "the share it stood down above"
        )
    if not c.guard_lag_on_deg <= c.guard_lag_deg:
        raise ParamError(
            f"controller.guard_lag_on_deg = {c.guard_lag_on_deg!r} must be at most "
            f"controller.guard_lag_deg = {c.guard_lag_deg!r}: the cancellation comes back below "
            "the lag it stood down above"
        )
    lp = p.loop
    if lp.rt_priority > 0 and not lp.rt_others < lp.rt_priority:
        raise ParamError(
            f"loop.rt_others = {lp.rt_others!r} must be below loop.rt_priority = "
            f"{lp.rt_priority!r} (or 0): the engine thread first, the others after it"
        )
    o = p.openloop
    if not o.current_min_a < o.current_max_a:
        raise ParamError(
            f"openloop.current_min_a = {o.current_min_a!r} must be below "
            f"openloop.current_max_a = {o.current_max_a!r}"
        )


def with_values(p: Params, values: dict[str, Any]) -> Params:
    """A copy of ``p`` with ``{"section.key": value}`` applied and validated."""
    changes: dict[str, dict[str, Any]] = {}
    for name, value in values.items():
        section, _, k = name.partition(".")
        if section not in SECTIONS:
            raise ParamError(
                f"{name}: unknown section {section!r}; sections: {', '.join(SECTIONS)}"
            )
        fields = _section_fields(section)
        if k not in fields:
            raise ParamError(f"{name}: unknown key; {section} has {', '.join(fields)}")
        changes.setdefault(section, {})[k] = _coerce(name, fields[k], value)
    out = dataclasses.replace(
        p, **{s: dataclasses.replace(getattr(p, s), **kv) for s, kv in changes.items()}
    )
    _check_consistency(out)
    return out


def parse_toml(text: str, source: str = "--config") -> dict[str, Any]:
    """A TOML text as ``{"section.key": value}``; ParamError names ``source`` if it is not."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ParamError(f"{source}: not valid TOML ({e})") from None
    values: dict[str, Any] = {}
    for section, table in data.items():
        if not isinstance(table, dict):
            raise ParamError(f"{section} = {table!r}: expected a [{section}] table")
        for k, v in table.items():
            values[f"{section}.{k}"] = v
    return values


def load(config: Mapping[str, Any] | None = None, sets: list[str] | tuple[str, ...] = ()) -> Params:
    """Defaults, then ``config`` (``{"section.key": value}``, e.g. from :func:`parse_toml`),
    then ``--set section.key=value`` overrides."""
    values: dict[str, Any] = dict(config or {})
    for item in sets:
        name, eq, text = item.partition("=")
        if not eq:
            raise ParamError(f"--set {item!r}: expected section.key=value")
        values[name.strip()] = parse_value(text.strip())
    return with_values(Params(), values)


def to_dict(p: Params) -> dict[str, dict[str, Any]]:
    return dataclasses.asdict(p)


def table(p: Params | None = None) -> list[tuple[str, Any, str, str, str]]:
    """Rows (key, value, unit, allowed range, meaning) for every parameter."""
    p = p or Params()
    rows = []
    for section in SECTIONS:
        obj = getattr(p, section)
        for name, f in _section_fields(section).items():
            rows.append(
                (
                    f"{section}.{name}",
                    getattr(obj, name),
                    f.metadata["unit"],
                    describe_range(f),
                    f.metadata["doc"],
                )
            )
    return rows
