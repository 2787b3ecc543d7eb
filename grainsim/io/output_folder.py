"""Output folders: the one place that decides whether a command may write into a folder.

Every command that writes results (``grainsim run``, ``grainsim demo``,
``grainsim compare`` and the Python functions behind them) claims its output
folder with :func:`claim_output_folder` before it writes anything:

1. the folder is created if missing; an empty path (``--out ''``), a path
   naming a file, or a folder that cannot be created or written, is an
   :class:`OutputFolderError` (one line, no traceback in the CLI);
2. the folder is locked (:class:`FolderLock`): a lock file ``.grainsim.lock``
   holding the process id and host.  A second command claiming the folder
   while the first runs is refused, naming that process.  A lock left by a
   process that died (``kill -9``, a crash, a power cut) is taken over: the
   lock is an advisory ``flock`` on the file, which the operating system drops
   when its process ends, so "stale" never needs guessing;
3. the files already there that the command would write (its
   :class:`OutputNames`) are "in the way".  ``mode="new"`` refuses them,
   naming them; ``mode="overwrite"`` deletes them first, so the folder then
   holds only the new run's outputs; ``mode="continue"`` (resuming) keeps
   them.  A command's own input (the scene file being run, its particle
   file) is never deleted or written over, whatever the mode.

The lock is released, and its file removed, when the ``with`` block ends,
however it ends (Ctrl-C included).
"""

from __future__ import annotations

import fnmatch
import os
import socket
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX; grainsim runs on POSIX systems
    fcntl = None  # type: ignore[assignment]

__all__ = ["LOCK_NAME", "MODES", "FolderLock", "OutputFolderError", "OutputNames",
           "check_folder_path", "claim_output_folder"]

#: The lock file of a folder a command is writing into.
LOCK_NAME = ".grainsim.lock"
#: What :func:`claim_output_folder` does with the files in the way.
MODES = ("new", "overwrite", "continue")
#: Names of the files in the way listed in a message; the others are counted.
_LISTED = 8


class OutputFolderError(ValueError):
    """An output folder cannot be used: not a folder, not writable, locked, or files in the way.

    Attributes
    ----------
    folder : Path
    files : list of str
        The files in the way (names inside ``folder``), if that is the problem.
    """

    def __init__(self, message: str, folder: Path, files: list[str] | None = None) -> None:
        super().__init__(message)
        self.folder = folder
        self.files = list(files or [])


@dataclass(frozen=True)
class OutputNames:
    """The names a command writes into its output folder.

    Attributes
    ----------
    names : tuple of str
        Exact file names (``"log.csv"``).
    patterns : tuple of str
        Shell patterns (``"particles_*.vtu"``).
    """

    names: tuple[str, ...] = ()
    patterns: tuple[str, ...] = ()

    def matches(self, name: str) -> bool:
        """Whether a file called ``name`` is one of these outputs."""
        return name in self.names or any(fnmatch.fnmatchcase(name, p) for p in self.patterns)

    def existing(self, folder: Path) -> list[str]:
        """The outputs already in ``folder`` (sorted names; the lock file is never one)."""
        if not folder.is_dir():
            return []
        return sorted(entry.name for entry in os.scandir(folder)
                      if entry.name != LOCK_NAME and self.matches(entry.name))


def describe_files(files: list[str]) -> str:
    """``a, b, c and 5 more`` for a message."""
    shown = ", ".join(files[:_LISTED])
    return shown + (f" and {len(files) - _LISTED} more" if len(files) > _LISTED else "")


def _pid_alive(pid: int) -> bool:
    if os.name != "posix":  # os.kill(pid, 0) would end the process elsewhere: assume alive
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    except OSError:
        return False
    return True


def _lock_owner(text: str) -> tuple[int, str] | None:
    """``(pid, host)`` of a lock file's text ``"pid host"``; None if it is not that."""
    words = text.split()
    if len(words) >= 2 and words[0].isdigit():
        return int(words[0]), words[1]
    return None


class FolderLock:
    """An exclusive lock on a folder: ``<folder>/.grainsim.lock``, holding ``pid host``.

    The file is locked with ``flock`` while held, so a process that dies
    releases it at once and the next :meth:`acquire` takes it over; where the
    file system refuses ``flock``, the recorded process id is checked instead
    (alive on this host: refused; dead: taken over).

    Parameters
    ----------
    folder : Path
        An existing folder.
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def _holder(self) -> str:
        try:
            owner = _lock_owner(self.path.read_text(encoding="utf-8", errors="replace"))
        except OSError:
            return "another process"
        if owner is not None:
            pid, host = owner
            where = "" if host == socket.gethostname() else f" on host {host}"
            return f"grainsim process {pid}{where}"
        return "another process"

    def _refuse(self, checked_by_pid: bool = False) -> OutputFolderError:
        gone = f"; if no such run is going on, delete {self.path}" if checked_by_pid else ""
        return OutputFolderError(
            f"output folder {self.folder} is in use by {self._holder()} (lock file "
            f"{self.path}); wait for that run to end, or choose another output folder{gone}",
            self.folder)

    def _fallback_locked_by_other(self, fd: int) -> bool:
        """Without flock: whether the pid recorded in the file is alive on this host."""
        os.lseek(fd, 0, os.SEEK_SET)
        owner = _lock_owner(os.read(fd, 256).decode("utf-8", "replace"))
        if owner is None:
            return False
        pid, host = owner
        if host != socket.gethostname():
            return True  # cannot tell whether it lives: refuse
        return pid != os.getpid() and _pid_alive(pid)

    def acquire(self) -> FolderLock:
        """Take the lock, or raise :class:`OutputFolderError` naming its holder.

        Raises
        ------
        OutputFolderError
            When another live process holds it, or the folder is not writable.
        """
        if self.held:
            return self
        for _ in range(10):  # the file may be replaced between open and lock: retry
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as error:
                raise OutputFolderError(f"output folder {self.folder} is not writable "
                                        f"({error.strerror})", self.folder) from None
            try:
                if fcntl is not None:
                    try:
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    except BlockingIOError:
                        raise self._refuse() from None
                    except OSError:  # no flock on this file system: the pid decides
                        if self._fallback_locked_by_other(fd):
                            raise self._refuse(checked_by_pid=True) from None
                elif self._fallback_locked_by_other(fd):
                    raise self._refuse(checked_by_pid=True) from None
                try:
                    same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
                except FileNotFoundError:
                    same = False
                if not same:  # released and removed by its holder meanwhile: take the new one
                    os.close(fd)
                    continue
                os.ftruncate(fd, 0)
                os.lseek(fd, 0, os.SEEK_SET)
                os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
                os.fsync(fd)
            except BaseException:
                if self._fd is None:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
                raise
            self._fd = fd
            return self
        raise self._refuse()

    def release(self) -> None:
        """Remove the lock file and drop the lock (nothing if not held)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            self.path.unlink(missing_ok=True)  # unlinked before unlocking: see acquire
        finally:
            os.close(fd)

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def check_folder_path(folder: str | os.PathLike) -> Path:
    """``folder`` as a Path; an empty path (``--out ''``) is refused.

    ``Path("")`` is the current folder: an empty option would otherwise write
    there unasked.  Give ``"."`` for the current folder.

    Raises
    ------
    OutputFolderError
        For an empty (or all-blank) path.
    """
    text = os.fspath(folder)
    if not str(text).strip():
        raise OutputFolderError(f"the output folder path is empty ({text!r}); give a folder "
                                f"('.' for the current folder)", Path("."))
    return Path(text)


def _make_folder(folder: Path) -> None:
    if folder.exists() and not folder.is_dir():
        raise OutputFolderError(f"output folder {folder} is a file, not a folder", folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputFolderError(f"cannot create output folder {folder}: "
                                f"{error.strerror or error}", folder) from None


@contextmanager
def claim_output_folder(folder: str | Path, outputs: OutputNames, *, mode: str = "new",
                        inputs: Iterable[str | Path | None] = (),
                        advice: str = "choose another output folder") -> Iterator[Path]:
    """Create, lock and check an output folder for the ``with`` block; yields its path.

    Parameters
    ----------
    folder : str or Path
        The output folder (created with its parents if missing); not an
        empty path.
    outputs : OutputNames
        What the command writes there.
    mode : {"new", "overwrite", "continue"}
        What to do with the outputs already there: refuse, delete first, keep.
    inputs : iterable of paths
        The command's input files: never deleted or written over.
    advice : str
        Appended to the "files in the way" message: what the user can do.

    Raises
    ------
    OutputFolderError
        Before anything is written: see the module docstring.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    folder = check_folder_path(folder)
    _make_folder(folder)
    with FolderLock(folder):
        in_way = outputs.existing(folder)
        resolved = folder.resolve()
        for path in inputs:
            if path is None:
                continue
            path = Path(path).resolve()
            if path.parent == resolved and path.name in in_way:
                raise OutputFolderError(
                    f"{path} is this run's input and would be written over by an output of "
                    f"the same name; choose another output folder", folder, [path.name])
        if in_way and mode == "new":
            raise OutputFolderError(
                f"output folder {folder} holds files of a previous run, which this one would "
                f"replace: {describe_files(in_way)}; {advice}", folder, in_way)
        if mode == "overwrite":
            for name in in_way:
                (folder / name).unlink(missing_ok=True)
        yield folder
