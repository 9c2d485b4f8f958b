"""File helpers shared by the whole core: hashing, and the one way every command writes output.

Writing output (:func:`check_output_path`, :func:`atomic_output`):

* the destination is checked *before* any work starts (``memorytalker infer``, ``export``,
  ``eval --json``, ``train --out``, the studio's export): a missing or non-folder parent, a
  destination of the wrong kind (a folder where a file goes) or a folder where no file can be
  created is an :class:`~memorytalker.errors.ExportError` naming the path, at once; so is an
  output that names one of the command's own inputs (:func:`check_not_an_input`);
* every file is written to a unique hidden temporary sibling (``.NAME.tmp-1a2b3c4d.SUFFIX``,
  same folder, so the final ``os.replace`` is atomic and never touches another file of the
  user's) and replaced onto the destination only when complete; on *every* other exit
  (an error, a full disk, Ctrl-C, SIGTERM turned into an exception by
  :mod:`memorytalker.utils.signals`) the temporary is removed and the destination is left as
  it was.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import hashlib
import logging
import os
import shutil
import tempfile
import threading
import uuid
from pathlib import Path
from typing import Iterable, Iterator, Mapping

from memorytalker.errors import ExportError

log = logging.getLogger(__name__)

__all__ = ["sha256_file", "check_output_path", "atomic_output", "claim_output", "temp_sibling",
           "remove_path", "output_error", "output_path_arg", "removing_new_empty_dirs",
           "check_not_an_input", "remove_stale_siblings"]


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes (raises ``OSError`` when it cannot be read)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def output_error(err: OSError, path: str | os.PathLike, what: str = "write") -> ExportError:
    """A user-facing ExportError for an OSError raised while writing ``path``."""
    path = Path(path)
    if err.errno == errno.ENOSPC or "No space left" in str(err):
        return ExportError(f"disk full while writing {path}: free some space and try again")
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return ExportError(f"cannot {what} {path}: permission denied (read-only location?)")
    if err.errno == errno.ENOENT:
        if path.parent.is_dir():   # e.g. /proc: the folder exists, files cannot be made in it
            return ExportError(f"cannot {what} {path}: files cannot be created in {path.parent}")
        return ExportError(f"cannot {what} {path}: the folder {path.parent} does not exist")
    if err.errno == errno.ENOTDIR:
        return ExportError(f"cannot {what} {path}: {path.parent} is not a folder")
    return ExportError(f"cannot {what} {path}: {err.strerror or err}")


def _probe_writable(directory: Path, dest: Path) -> None:
    """Raise ExportError now (before any work) if files cannot be created in ``directory``."""
    try:
        fd, name = tempfile.mkstemp(prefix=".memorytalker-probe-", dir=directory)
    except OSError as err:
        if err.errno in (errno.ENOENT, errno.EACCES, errno.EPERM, errno.EROFS):
            reason = "permission denied" if err.errno in (errno.EACCES, errno.EPERM) else (
                "read-only file system" if err.errno == errno.EROFS else "it does not take new files")
            raise ExportError(f"cannot write {dest}: files cannot be created in {directory} "
                              f"({reason})") from err
        raise output_error(err, dest) from err
    os.close(fd)
    os.unlink(name)


def check_output_path(path: str | os.PathLike, *, is_dir: bool = False, probe: bool = True,
                      create: bool = False) -> Path:
    """Validate an output path before any work starts; returns it as a Path.

    ``path`` must be non-empty, its folder must exist and be a folder, and (``probe``) take a
    new file; a file destination must not be a folder, a folder destination (``is_dir``: PNG
    or mesh frames, a training run) must not be a file. ``create``: missing folders on the
    way will be made (a training run's ``out``), so the nearest existing one is checked.
    Raises ExportError naming the path.
    """
    if path is None or not str(path).strip():
        raise ExportError("no output path given")
    p = Path(path).expanduser()
    if create:                       # folders on the way will be made: check the nearest one
        near = p
        while not near.exists() and near != near.parent:
            near = near.parent
        if not near.is_dir():
            raise ExportError(f"cannot write into {p}: {near} is a file, not a folder")
        if not is_dir and p.is_dir():
            raise ExportError(f"cannot write {p}: it is a folder")
        if probe:
            _probe_writable(near, p)
        return p
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise ExportError(f"cannot write {p}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise ExportError(f"cannot write {p}: {parent} is not a folder")
    if is_dir:
        if p.exists() and not p.is_dir():
            raise ExportError(f"cannot write into {p}: it is a file, not a folder")
    elif p.is_dir():
        raise ExportError(f"cannot write {p}: it is a folder")
    if probe:
        _probe_writable(parent, p)   # the temporary sibling is made there
    return p


def check_not_an_input(outputs: Iterable[str | os.PathLike | None],
                       inputs: Mapping[str, Iterable[str | os.PathLike | None]]) -> None:
    """Raise ExportError when an output path names one of the command's input files
    (``inputs``: what each is, e.g. ``{"the audio": [clip], "the checkpoint": [ckpt]}``):
    writing it would destroy the input. Missing paths and None are ignored; a
    ``templates.pkl:SUBJECT`` input counts as its file."""
    def key(p: str | os.PathLike) -> Path | None:
        q = Path(str(p).split(".pkl:", 1)[0] + ".pkl") if ".pkl:" in str(p) else Path(p)
        q = q.expanduser()
        return q.resolve() if q.is_file() else None

    taken = {key(p): what for what, paths in inputs.items() for p in paths if p is not None}
    taken.pop(None, None)
    for out in outputs:
        if out is not None and key(out) in taken:
            raise ExportError(f"cannot write {out}: it is {taken[key(out)]} of this command; "
                              "give another output path (nothing was written)")


def output_path_arg(text: str) -> Path:
    """argparse ``type=`` for an output path: refuses an empty string (``-o ""``)."""
    if not str(text).strip():
        raise argparse.ArgumentTypeError("no output path given (empty string)")
    return Path(text)


def temp_sibling(dest: Path, tag: str = "tmp", suffix: str | None = None) -> Path:
    """A unique hidden temporary path beside ``dest`` (same filesystem: atomic replace):
    ``.STEM.TAG-PID-1a2b3c4d.SUFFIX`` (a folder, ``suffix=""``: ``.NAME.TAG-PID-1a2b3c4d``).
    The writer's pid in the name lets a later run find what a killed run left
    (:func:`remove_stale_siblings`)."""
    sfx = dest.suffix if suffix is None else suffix
    stem = dest.name if sfx == "" else dest.stem
    return dest.parent / f".{stem}.{tag}-{os.getpid()}-{uuid.uuid4().hex[:8]}{sfx}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:          # someone else's process: alive
        return True
    return True


def remove_stale_siblings(dest: str | os.PathLike, tag: str) -> list[Path]:
    """Remove the temporaries beside ``dest`` that a killed run left (the files and folders
    of :func:`temp_sibling` with this ``tag``) whose process no longer exists; return them.
    A live process's temporaries (another run writing the same output now) are kept."""
    d = Path(dest)
    prefixes = {f".{d.stem}.{tag}-", f".{d.name}.{tag}-"}
    removed = []
    try:
        entries = list(d.parent.iterdir())
    except OSError:
        return removed
    for q in entries:
        prefix = next((x for x in prefixes if q.name.startswith(x)), None)
        if prefix is None:
            continue
        pid_text = q.name[len(prefix):].split("-", 1)[0]
        if not pid_text.isdigit() or int(pid_text) == os.getpid() or _pid_alive(int(pid_text)):
            continue
        remove_path(q)
        if not q.exists():
            log.warning("removed %s, left by an earlier run that was killed (process %s)", q, pid_text)
            removed.append(q)
    return removed


def remove_path(path: Path | None) -> None:
    """Remove a temporary file or folder (best effort, never raises)."""
    if path is None:
        return
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    except OSError as err:  # pragma: no cover - best effort cleanup
        log.warning("could not remove temporary %s: %s", path, err)


_WRITING: set[Path] = set()
_WRITING_LOCK = threading.Lock()


@contextlib.contextmanager
def claim_output(dest: str | os.PathLike) -> Iterator[Path]:
    """Hold ``dest`` for one writer of this process while inside: a second concurrent write
    to the same file (two exports from the studio) is an ExportError at once, instead of two
    exports that both report success while one silently replaces the other."""
    key = Path(dest).expanduser().resolve()
    with _WRITING_LOCK:
        if key in _WRITING:
            raise ExportError(f"{dest} is being written by another export right now; choose "
                              "another file or wait until that one is done")
        _WRITING.add(key)
    try:
        yield Path(dest)
    finally:
        with _WRITING_LOCK:
            _WRITING.discard(key)


@contextlib.contextmanager
def atomic_output(dest: str | os.PathLike) -> Iterator[Path]:
    """Yield a unique temporary path beside ``dest``; on success ``os.replace`` it onto
    ``dest``. On any exception (KeyboardInterrupt and :class:`~memorytalker.utils.signals.
    Terminated` included) the temporary is removed and ``dest`` is untouched; an OSError
    becomes an ExportError naming ``dest`` (disk full, permission denied, ...)."""
    dest = check_output_path(dest, probe=False)
    with claim_output(dest):
        tmp = temp_sibling(dest, "tmp")
        try:
            yield tmp
            os.replace(tmp, dest)
        except OSError as err:
            remove_path(tmp)
            raise output_error(err, dest) from err
        except BaseException:
            remove_path(tmp)
            raise


@contextlib.contextmanager
def removing_new_empty_dirs(path: str | os.PathLike) -> Iterator[Path]:
    """On an exception inside, remove the folders of ``path`` (itself and its missing parents)
    that did not exist on entry and are still empty: a failed run leaves no empty folders."""
    p = Path(path)
    new = [q for q in [p, *p.parents] if not q.exists()]
    try:
        yield p
    except BaseException:
        for q in new:                # deepest first
            with contextlib.suppress(OSError):
                q.rmdir()            # only succeeds when empty
        raise
