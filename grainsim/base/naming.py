"""The name rule of add-ons (outlets, insertions, meshes): one word, unique per simulation."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["check_word", "unique_name"]


def check_word(kind: str, name: object) -> str | None:
    """``name`` if it is None or a non-empty word (letters, digits, ``_``, ``-``).

    Raises
    ------
    ValueError
        Naming ``kind`` (``"outlet"``, ``"insertion"``) and the bad name.
    """
    if name is not None and (not isinstance(name, str) or not name
                             or not all(c.isalnum() or c in "_-" for c in name)):
        raise ValueError(f"{kind} name must be a non-empty word (letters, digits, _ or -), "
                         f"got {name!r}")
    return name


def unique_name(kind: str, name: str | None, taken: Sequence[str]) -> str:
    """``name``, or ``<kind><k>`` (k = how many are taken) when None; refused if taken."""
    chosen = name or f"{kind}{len(taken)}"
    if chosen in taken:
        raise ValueError(f"an {kind} named {chosen!r} is already attached" if kind[0] in "aeiou"
                         else f"a {kind} named {chosen!r} is already attached")
    return chosen
