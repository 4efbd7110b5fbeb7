"""Parameters for a command: the defaults, ``--config FILE`` (TOML) and ``--set`` overrides."""

from __future__ import annotations

from pathlib import Path

from ..engine import params as params_mod


def read_config(path: str | Path) -> dict:
    """The ``{"section.key": value}`` of a TOML file; ParamError names the file if it is none."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise params_mod.ParamError(f"--config {path}: no such file") from None
    return params_mod.parse_toml(text, f"--config {path}")


def load(config: str | Path | None, sets=()) -> params_mod.Params:
    """The parameters of a command line: defaults, the TOML file ``config``, then ``sets``."""
    return params_mod.load(read_config(config) if config is not None else None, sets)
