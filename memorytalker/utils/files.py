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
  it was;
* a destination that is a symbolic link is written at the link's target (atomically there:
  the link stays); a device, a named pipe (FIFO) or a socket is refused, and nothing is ever
  renamed over anything but a regular file; a name longer than the file system takes
  (255 bytes) is refused before any work;
* :func:`output_set`: several outputs of one command (an export's mp4, npz, csv, ...) are
  written as a set: every temporary is finished first, then all are replaced together;
  a failure anywhere leaves every destination as it was.

Reading input (:func:`check_input_file`): a device, a named pipe or a socket given as an input
file (a checkpoint, a template, a config) is refused before it is opened: reading one blocks
for ever or never ends.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import hashlib
import logging
import os
import pickle
import re
import shutil
import stat
import tempfile
import threading
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from memorytalker.errors import ExportError, MemoryTalkerError
from memorytalker.utils.signals import signals_deferred

log = logging.getLogger(__name__)

__all__ = ["sha256_file", "check_output_path", "atomic_output", "claim_output", "temp_sibling",
           "remove_path", "output_error", "output_path_arg", "removing_new_empty_dirs",
           "check_not_an_input", "remove_stale_siblings", "check_input_file", "output_set",
           "special_file_kind", "NAME_MAX", "commit_output", "read_pickle_latin1"]

#: The longest file name (bytes) the usual file systems take (ext4, xfs, btrfs, tmpfs, NTFS).
NAME_MAX = 255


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
    if err.errno == errno.ENAMETOOLONG:
        return ExportError(f"cannot {what} {path}: the name is too long for the file system")
    return ExportError(f"cannot {what} {path}: {err.strerror or err}")


def special_file_kind(path: str | os.PathLike) -> str | None:
    """What ``path`` is when it exists (through symbolic links) and is neither a regular file
    nor a folder: "a device", "a named pipe (FIFO)", "a socket"; None otherwise."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return None


def check_input_file(path: str | os.PathLike, error: type[MemoryTalkerError] = MemoryTalkerError,
                     what: str = "input") -> Path:
    """``path`` as a Path; raises ``error`` naming it when it is a device, a named pipe (FIFO)
    or a socket: opening one blocks until something writes to it (for ever, and out of reach
    of SIGTERM's cleanup), or streams without end. Call it before opening any input file;
    missing files and folders are left to the reader's own messages."""
    p = Path(path)
    long = _long_part(p)
    if long is not None:
        raise error(f"{_short(long[0])}: no such file (the name is {long[1]} bytes long; file "
                    f"names have at most {NAME_MAX})")
    kind = special_file_kind(p)
    if kind is not None:
        raise error(f"{p}: not a regular file ({kind}); give the {what} as an ordinary file")
    return p


#: The only globals a pickle read by :func:`read_pickle_latin1` may name: numpy arrays, dtypes and scalars, and plain
#: containers. Anything else (a class, a function to call) is refused before it runs.
_SAFE_PICKLE_GLOBALS = frozenset({
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy", "array"), ("collections", "OrderedDict"),
    ("builtins", "bytearray"), ("_codecs", "encode"),  # protocol-2 pickles carry array bytes as text
})


class _ArrayUnpickler(pickle.Unpickler):
    """An unpickler that builds numpy arrays and containers and nothing else."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _SAFE_PICKLE_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refused {module}.{name}: only numpy arrays and plain containers are read")


def read_pickle_latin1(path: str | os.PathLike, what: str,
                       error: type[MemoryTalkerError] = MemoryTalkerError) -> Any:
    """Unpickle ``path`` with ``encoding="latin-1"`` (Python-2 pickles of numpy arrays).

    A restricted unpickler: only numpy arrays, dtypes, scalars and plain containers are built,
    so a pickle that would run code is refused without running it (FaceFormer's
    ``templates.pkl``, FLAME's ``FLAME_masks.pkl``). Raises ``error`` naming ``path`` when it
    is missing, unreadable or refused.
    """
    path = check_input_file(path, error, what)
    if not path.is_file():
        raise error(f"{what} not found: {path}")
    try:
        with path.open("rb") as f:
            return _ArrayUnpickler(f, encoding="latin-1").load()
    except Exception as exc:  # any unpickling failure is a bad file
        raise error(f"cannot read {what} {path}: {type(exc).__name__}: {exc}") from exc


def _output_target(p: Path) -> Path:
    """Where writing ``p`` goes: the target of a symbolic link (resolved; a dangling link's
    target is created), else ``p`` itself."""
    if not p.is_symlink():
        return p
    try:
        return Path(os.path.realpath(p, strict=True))
    except FileNotFoundError:
        return Path(os.path.realpath(p))
    except OSError as err:           # a loop of links
        raise ExportError(f"cannot write {p}: the symbolic link cannot be followed "
                          f"({err.strerror or err})") from None


def _name_max(directory: Path) -> int:
    """The longest name ``directory``'s file system takes (NAME_MAX when it cannot tell)."""
    try:
        return int(os.pathconf(directory, "PC_NAME_MAX"))
    except (OSError, ValueError):    # a missing folder, or a name too long itself
        return NAME_MAX


def _long_part(p: Path, limit: int = NAME_MAX) -> tuple[str, int] | None:
    """The first part of ``p`` longer than ``limit`` bytes and its length, or None."""
    for part in p.parts:
        n = len(os.fsencode(part))
        if n > limit:
            return part, n
    return None


def _short(name: str) -> str:
    return name if len(name) <= 60 else f"{name[:40]}...{name[-12:]}"


def _check_name_length(p: Path, directory: Path) -> None:
    limit = _name_max(directory)
    long = _long_part(p, limit)
    if long is not None:
        raise ExportError(f"cannot write {_short(long[0])}: the name is {long[1]} bytes long, "
                          f"file names can have at most {limit} bytes; choose a shorter name")


def _refuse_special(p: Path, shown: Path | None = None) -> None:
    kind = special_file_kind(p)
    if kind is not None:
        raise ExportError(f"cannot write {shown or p}: it is {kind}, not a regular file; give the "
                          "path of a file (nothing is written to devices, pipes or sockets)")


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
    or mesh frames, a training run) must not be a file; no destination may be a device, a
    named pipe or a socket, nor have a name longer than the file system takes. ``create``:
    missing folders on the way will be made (a training run's ``out``), so the nearest
    existing one is checked. Returns the path to write: ``path`` itself, or the target of the
    symbolic link ``path`` is. Raises ExportError naming the path.
    """
    if path is None or not str(path).strip():
        raise ExportError("no output path given")
    given = Path(path).expanduser()
    _check_name_length(given, given.parent)   # before any stat: the name itself is refused
    p = _output_target(given)        # a symbolic link: its target is written
    _refuse_special(p, given)
    if create:                       # folders on the way will be made: check the nearest one
        near = p if is_dir else (p.parent if str(p.parent) else Path("."))
        while not near.exists() and near != near.parent:
            near = near.parent
        if not near.is_dir():
            raise ExportError(f"cannot write into {given}: {near} is a file, not a folder")
        if not is_dir and p.is_dir():
            raise ExportError(f"cannot write {given}: it is a folder")
        _check_name_length(p, near)
        if probe:
            _probe_writable(near, given)
        return p
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise ExportError(f"cannot write {given}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise ExportError(f"cannot write {given}: {parent} is not a folder")
    if is_dir:
        if p.exists() and not p.is_dir():
            raise ExportError(f"cannot write into {given}: it is a file, not a folder")
    elif p.is_dir():
        raise ExportError(f"cannot write {given}: it is a folder")
    _check_name_length(p, parent)
    if probe:
        _probe_writable(parent, given)   # the temporary sibling is made there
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
        try:
            return q.resolve() if q.is_file() else None
        except OSError:              # a name too long for the file system: no such file
            return None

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
    (:func:`remove_stale_siblings`). A long ``STEM`` is shortened so that the name fits
    :data:`NAME_MAX` bytes."""
    sfx = dest.suffix if suffix is None else suffix
    stem = dest.name if sfx == "" else dest.stem
    rest = f".{tag}-{os.getpid()}-{uuid.uuid4().hex[:8]}{sfx}"
    return dest.parent / f".{_fit_stem(stem, rest)}{rest}"


def _fit_stem(stem: str, rest: str) -> str:
    """``stem`` cut (at a character boundary) so that ``"." + stem + rest`` fits NAME_MAX bytes."""
    room = NAME_MAX - 1 - len(os.fsencode(rest))
    raw = os.fsencode(stem)
    return raw[:room].decode("utf-8", "ignore") if len(raw) > room else stem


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
    pattern = re.compile(rf"^\.(.+)(\.{re.escape(tag)}-(\d+)-[0-9a-f]{{8}}.*)$")
    removed: list[Path] = []
    try:
        entries = list(d.parent.iterdir())
    except OSError:
        return removed
    for q in entries:
        m = pattern.match(q.name)
        if m is None or m.group(1) not in {_fit_stem(d.stem, m.group(2)), _fit_stem(d.name, m.group(2))}:
            continue
        pid = int(m.group(3))
        if pid == os.getpid() or _pid_alive(pid):
            continue
        remove_path(q)
        if not q.exists():
            log.warning("removed %s, left by an earlier run that was killed (process %s)", q, pid)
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
    exports that both report success while one silently replaces the other. Inside an
    :func:`output_set` the claim is held to the set's end (and the set's writers may share a
    destination, such as one folder of PNG and OBJ frames)."""
    key = Path(dest).expanduser().resolve()
    outputs = _current_set()
    if outputs is not None and key in outputs.keys:
        yield Path(dest)
        return
    with _WRITING_LOCK:
        if key in _WRITING:
            raise ExportError(f"{dest} is being written by another export right now; choose "
                              "another file or wait until that one is done")
        _WRITING.add(key)

    def release() -> None:
        with _WRITING_LOCK:
            _WRITING.discard(key)

    if outputs is not None:
        outputs.keys.add(key)
        outputs.claims.callback(release)
        yield Path(dest)
        return
    try:
        yield Path(dest)
    finally:
        release()


class _OutputSet:
    """The outputs of one :func:`output_set`: the claims on their destinations (held to the
    end) and, per output, how to put it in place and how to throw it away."""

    def __init__(self) -> None:
        self.claims = contextlib.ExitStack()
        self.keys: set[Path] = set()
        self.pending: list[tuple[Path, Callable[[], None], Callable[[], None]]] = []

    def discard(self, start: int = 0) -> None:
        for _, _, discard in self.pending[start:]:
            discard()

    def commit(self) -> None:
        with signals_deferred():          # all of them, or (a signal) none
            for i, (dest, commit, _discard) in enumerate(self.pending):
                try:
                    commit()
                except BaseException as err:
                    self.discard(i)
                    if isinstance(err, OSError):
                        raise output_error(err, dest) from err
                    raise


_SETS = threading.local()


def _current_set() -> _OutputSet | None:
    return getattr(_SETS, "current", None)


@contextlib.contextmanager
def output_set() -> Iterator[None]:
    """Write the outputs made inside (:func:`atomic_output`, frame folders) as one set: each is
    finished in its temporary, and only when the block ends without an error are they all
    put in place, one after the other, with the termination signals held back; an error (or
    Ctrl-C, SIGTERM) anywhere inside removes every temporary and leaves every destination as
    it was. The destinations stay claimed (:func:`claim_output`) to the end. Per thread; a
    nested ``output_set`` joins the outer one."""
    if _current_set() is not None:
        yield
        return
    outputs = _OutputSet()
    _SETS.current = outputs
    try:
        with outputs.claims:
            try:
                yield
            except BaseException:
                _SETS.current = None
                outputs.discard()
                raise
            _SETS.current = None
            outputs.commit()
    finally:
        _SETS.current = None


def commit_output(dest: str | os.PathLike, commit: Callable[[], None],
                  discard: Callable[[], None]) -> None:
    """Put a finished output in place: ``commit()`` now, or at the end of the current
    :func:`output_set` (``discard()`` there when the set fails). ``discard()`` also runs when
    ``commit()`` raises; an OSError becomes an ExportError naming ``dest``."""
    outputs = _current_set()
    if outputs is not None:
        outputs.pending.append((Path(dest), commit, discard))
        return
    try:
        commit()
    except OSError as err:
        discard()
        raise output_error(err, dest) from err
    except BaseException:
        discard()
        raise


def _replace_output(tmp: Path, target: Path, shown: str | os.PathLike | None = None) -> None:
    """``os.replace(tmp, target)``, refusing (ExportError) when ``target`` has become a device,
    a pipe or a socket since it was checked: nothing is renamed over a special file."""
    _refuse_special(target, Path(shown) if shown is not None else None)
    os.replace(tmp, target)


@contextlib.contextmanager
def atomic_output(dest: str | os.PathLike) -> Iterator[Path]:
    """Yield a unique temporary path beside ``dest``; on success ``os.replace`` it onto
    ``dest`` (onto its target when ``dest`` is a symbolic link; inside an :func:`output_set`
    at the set's end). On any exception (KeyboardInterrupt and :class:`~memorytalker.utils.
    signals.Terminated` included) the temporary is removed and ``dest`` is untouched; an
    OSError becomes an ExportError naming ``dest`` (disk full, permission denied, ...).
    Temporaries of ``dest`` that a killed run left are removed first (with a log line)."""
    target = check_output_path(dest, probe=False)
    with claim_output(target):
        remove_stale_siblings(target, "tmp")     # what a killed run left beside it
        tmp = temp_sibling(target, "tmp")
        try:
            yield tmp
        except OSError as err:
            remove_path(tmp)
            raise output_error(err, dest) from err
        except BaseException:
            remove_path(tmp)
            raise
        commit_output(dest, lambda: _replace_output(tmp, target, dest), lambda: remove_path(tmp))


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
