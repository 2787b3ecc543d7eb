"""The error every scene-file and particle-file problem raises."""

from __future__ import annotations

from pathlib import Path

__all__ = ["SceneError", "not_utf8"]


class SceneError(ValueError):
    """A scene file or particle file is invalid; raised before anything runs.

    The message names the file, the line (where one is known) and the key or
    column at fault, e.g. ``scene.toml:12: physics.model: unknown model 'hertzz'``.

    Attributes
    ----------
    path : pathlib.Path or None
        The file at fault.
    line : int or None
        1-based line number in that file, where known.
    key : str or None
        Dotted scene key (``"particles.radius.min"``) or particle-file column.
    """

    def __init__(self, message: str, *, path: str | Path | None = None, line: int | None = None,
                 key: str | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.line = line
        self.key = key
        self.reason = message
        where = ""
        if self.path is not None:
            where = f"{self.path}:{line}: " if line is not None else f"{self.path}: "
        what = f"{key}: " if key else ""
        super().__init__(f"{where}{what}{message}")


def not_utf8(path: Path, error: UnicodeDecodeError) -> str:
    """Where a file stops being UTF-8 text, for a message: line and byte."""
    with open(path, "rb") as handle:
        raw = handle.read(error.start + 1)
    line = raw[:error.start].count(b"\n") + 1
    return (f"line {line}: not UTF-8 text (byte 0x{raw[error.start]:02x} at offset "
            f"{error.start}); save the file as UTF-8")
