"""Reading ``.npz`` archives safely, with errors that name the file and say what is wrong.

grainsim's ``.npz`` files (checkpoints, particle files) hold plain numeric and
text arrays only, so they are always read with ``allow_pickle=False``: an
archive holding Python objects is refused, never loaded unsafely.  A file that
is not an archive at all (a scene file or a CSV given by mistake) is named as
such rather than reported with NumPy's advice about pickles.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import SceneError

__all__ = ["read_npz"]

#: The first bytes of a zip archive (``.npz``): a local file header, or an empty archive.
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")


def _looks_like_text(head: bytes) -> bool:
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return b"\x00" not in head


def _reason(error: Exception) -> str:
    """NumPy's message, unless it speaks of pickles (whose advice must not be passed on)."""
    text = f"{type(error).__name__}: {error}"
    if "pickle" in text.lower():
        return "it holds Python objects (pickled data), which grainsim never writes"
    return text


def read_npz(path: str | Path, what: str, text_hint: str = "") -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` archive at ``path``, loaded with ``allow_pickle=False``.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file should be (``"grainsim checkpoint"``), for messages.
    text_hint : str, optional
        Added to the message when the file is text (e.g. how to run a scene).

    Returns
    -------
    dict of str to ndarray

    Raises
    ------
    SceneError
        Naming the file: empty, not a ``.npz`` archive (and whether it is
        text), a damaged archive, or an entry holding Python objects.
    """
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            head = handle.read(512)
    except OSError as error:
        raise SceneError(f"cannot read the {what}: {error.strerror or error}",
                         path=path) from None
    if not head:
        raise SceneError(f"not a {what}: the file is empty (0 bytes), truncated or never "
                         f"finished writing", path=path)
    if head[:4] not in _ZIP_MAGIC:
        kind = f"it is a text file{text_hint}" if _looks_like_text(head) else \
            "it is not a NumPy .npz archive"
        raise SceneError(f"not a {what}: {kind}", path=path)
    data: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as archive:
            for name in archive.files:
                try:
                    data[name] = archive[name]
                except ValueError as error:
                    if "pickle" in str(error).lower() or "object" in str(error).lower():
                        raise SceneError(f"entry {name!r} holds Python objects, which a "
                                         f"{what} never contains; it is not loaded",
                                         path=path, key=name) from None
                    raise
    except SceneError:
        raise
    except Exception as error:  # a truncated or damaged archive: numpy raises several types
        raise SceneError(f"not a readable {what}: {_reason(error)}", path=path) from None
    return data
