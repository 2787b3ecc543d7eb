"""A small TOML writer, for the text of a scene config (:meth:`grainsim.io.scene.Scene.to_toml`).

Python reads TOML (:mod:`tomllib`) but does not write it.  A scene config is
nested tables of numbers, strings, booleans and lists of them, which these few
lines write so that :func:`grainsim.io.scene.parse_scene` reads back the same
values (floats by ``repr``, so exactly); no dependency is needed for that.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

__all__ = ["dump_toml"]


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as a TOML value")


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_\-]+", key) else json.dumps(key)


def dump_toml(config: dict, prefix: str = "") -> str:
    """TOML text of nested dicts of numbers, strings, booleans and lists.

    Parameters
    ----------
    config : dict
        Tables (dicts) and values: bool, int, float, str, or lists of them;
        a list of tables is written as an array of tables (``[[name]]``).
        A table's values come before its sub-tables, each under its header.
    prefix : str
        Dotted name of the table ``config`` is (``""``: the document).

    Returns
    -------
    str

    Raises
    ------
    TypeError
        For a value of another type.

    Examples
    --------
    >>> print(dump_toml({"run": {"steps": 10, "dt": "auto"}, "box": {"lo": [0.0, 1e-3]}}))
    [run]
    steps = 10
    dt = "auto"
    <BLANKLINE>
    [box]
    lo = [0.0, 0.001]
    <BLANKLINE>
    """
    def is_table_list(v: Any) -> bool:
        return isinstance(v, list) and bool(v) and all(isinstance(t, dict) for t in v)

    scalars = [(k, v) for k, v in config.items()
               if not isinstance(v, dict) and not is_table_list(v)]
    tables = [(k, v) for k, v in config.items() if isinstance(v, dict)]
    table_lists = [(k, v) for k, v in config.items() if is_table_list(v)]
    lines = []
    if prefix and (scalars or not tables):
        lines.append(f"[{prefix}]")
    lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars]
    text = "\n".join(lines) + ("\n" if lines else "")
    for key, table in tables:
        name = f"{prefix}.{_toml_key(key)}" if prefix else _toml_key(key)
        text += ("\n" if text else "") + dump_toml(table, name)
    for key, items in table_lists:  # arrays of tables: [[name]] per item
        name = f"{prefix}.{_toml_key(key)}" if prefix else _toml_key(key)
        for item in items:
            inner = {k: v for k, v in item.items() if not isinstance(v, dict)}
            lines = [f"[[{name}]]"] + [f"{_toml_key(k)} = {_toml_value(v)}"
                                        for k, v in inner.items()]
            text += ("\n" if text else "") + "\n".join(lines) + "\n"
            for key2, table in item.items():
                if isinstance(table, dict):  # belongs to the item just opened
                    text += "\n" + dump_toml(table, f"{name}.{_toml_key(key2)}")
    return text
