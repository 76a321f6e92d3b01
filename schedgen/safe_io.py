"""Safe output files: every file schedgen writes goes through here.

Rules (README, "Files"):

- an output path is checked before any work: it must not be a directory, device, FIFO or socket
  (never replaced), not an input of the command (same inode: real paths, hard links and symlinks
  are all caught), not read-only (refused by its mode bits, so the rule holds for root too), and
  its directory must exist and be writable;
- writes are atomic: a temporary file beside the target, flushed to disk, then renamed over it
  (the resume store's chunk files are not flushed: a checksum catches one a power cut left
  partial, and it is recomputed); on any failure (full disk, quota, I/O error, interruption)
  the temporary file is removed and the previous file is left byte for byte as it was;
- a new file gets the permissions the umask allows (``0666 & ~umask``), a replaced file keeps its
  mode;
- HDF5 files are built in memory (HDF5 "core" driver) and written out in one piece, so the HDF5
  library never meets a full disk (it can crash when it does);
- an in-place update (read the file, change it, rename the result over it) holds an advisory
  lock on the file's directory for that read-modify-write, so two schedgen processes updating
  the same file at once are serialized, and neither update is lost (the lock is on the
  directory, not on the file: HDF5 takes its own locks on the files it opens).

Every problem is an :class:`~schedgen.errors.OutputError`: one line naming the path and the cause.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from schedgen.errors import OutputError

__all__ = ["check_output", "file_name", "atomic_path", "atomic_bytes", "atomic_text", "atomic_hdf5", "update_lock", "describe_os_error",
           "new_file_mode", "UPDATE_LOCK_TIMEOUT"]

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"))


def describe_os_error(exc: BaseException) -> str:
    """A short cause for an OSError: ``no space left on device``, ``permission denied`` ..."""
    if isinstance(exc, OSError):
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return "no space left on device (or quota exceeded)"
        if exc.errno == errno.EFBIG:
            return "file too large (file size limit reached)"
        if exc.errno == errno.EROFS:
            return "read-only file system"
        if exc.strerror:
            return exc.strerror[0].lower() + exc.strerror[1:]
    return f"{type(exc).__name__}: {exc}"


def new_file_mode() -> int:
    """Permissions of a newly created file under the current umask (``0666 & ~umask``)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def _read_only(st: os.stat_result, path: Path, access: int) -> bool:
    """No write bit for anyone (root included), or not writable by this user."""
    return (st.st_mode & 0o222) == 0 or not os.access(path, access)


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output(path: str | Path, inputs: Iterable[str | Path] = (), what: str = "output") -> Path:
    """Check that ``path`` may be written, before any work is done.

    Parameters
    ----------
    path : str or Path
        The file to write (it may or may not exist; a symlink is followed to its target).
    inputs : iterable of path
        Files the command reads: the output must not be any of them.
    what : str
        Prefix of the error message (``"output"``, ``"export-c"`` ...).

    Returns
    -------
    Path
        The real path that will be replaced (symlinks resolved).

    Raises
    ------
    OutputError
        Naming the path and the reason.
    """
    file_name(path, what)
    shown = Path(path)
    real = Path(os.path.realpath(shown))
    directory = real.parent
    if not directory.exists():
        if os.path.islink(shown):  # the link's own directory exists; its target's does not
            raise OutputError(f"{what}: '{shown}' is a symbolic link to '{os.readlink(shown)}', whose directory "
                              f"'{directory}' does not exist")
        raise OutputError(f"{what}: directory '{shown.parent}' does not exist")
    if not directory.is_dir():
        raise OutputError(f"{what}: '{shown.parent}' is not a directory")
    if os.path.lexists(real):
        try:
            st = os.stat(real)
        except OSError as exc:
            raise OutputError(f"{what}: cannot inspect '{shown}': {describe_os_error(exc)}") from None
        for test, kind in _KINDS:
            if test(st.st_mode):
                raise OutputError(f"{what}: '{shown}' is {kind}, not a regular file; refusing to replace it")
        for item in inputs:
            if _same(real, Path(item)):
                raise OutputError(f"{what}: '{shown}' is the input file '{item}'; refusing to overwrite an input "
                                  "(choose another output name)")
        if _read_only(st, real, os.W_OK):
            raise OutputError(f"{what}: '{shown}' is read-only (mode {stat.S_IMODE(st.st_mode):04o}); "
                              "refusing to replace it (chmod u+w it or choose another name)")
    dst = os.stat(directory)
    if _read_only(dst, directory, os.W_OK | os.X_OK):
        raise OutputError(f"{what}: cannot write in directory '{directory}': read-only "
                          f"(mode {stat.S_IMODE(dst.st_mode):04o}) or read-only file system")
    return real


def file_name(path: str | Path, what: str = "output") -> None:
    """Refuse a file output written as a directory, ``results/`` (pathlib drops the slash: it
    would write a file named ``results``). The CLI passes the text as typed
    (:func:`schedgen.cli.exit_codes.as_typed`)."""
    if isinstance(path, str) and path.endswith(("/", os.sep)):
        raise OutputError(f"{what}: '{path}' ends with '/', so it names a directory; expected a file name "
                          f"(e.g. '{path}{_example(what)}')")


def _example(what: str) -> str:
    """A file name for ``what``'s output, for the messages."""
    return {"export-c": "gains.h", "export-jsbsim": "fcs.xml", "report": "report.html", "init": "my.toml"}.get(
        what, "schedule.h5")


def _fsync_path(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path, inputs: Iterable[str | Path] = (), what: str = "output",
                mode: int | None = None, durable: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write; rename it over ``path`` on success.

    The temporary name ends with the target's suffix (so tools that look at it, e.g.
    matplotlib's ``savefig``, pick the right format). On any exception the temporary file is
    removed and ``path`` is untouched; an ``OSError`` becomes :class:`OutputError`.

    Parameters
    ----------
    path : str or Path
    inputs : iterable of path
        Files the command reads (see :func:`check_output`).
    what : str
        Message prefix.
    mode : int, optional
        Permissions of the result (default: a replaced file keeps its mode, a new one follows
        the umask).
    durable : bool
        Flush the file to disk before the rename (default). Without, the rename is still atomic
        for every process (an interrupted write never shows), but after a power cut the file may
        be empty or partial: only for files whose readers check them (the resume store's
        checksummed chunks), where the flush is ~10 ms of a short run for nothing.
    """
    shown = Path(path)
    real = check_output(shown, inputs, what)
    old = os.stat(real) if real.exists() else None
    if mode is None:
        mode = stat.S_IMODE(old.st_mode) if old is not None else new_file_mode()
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{real.name[:80]}.", suffix=f".tmp{real.suffix[:20]}", dir=real.parent)
    except OSError as exc:
        raise OutputError(f"{what}: cannot write in directory '{real.parent}': {describe_os_error(exc)}") from None
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, mode)
        if old is not None and os.geteuid() == 0 and (old.st_uid, old.st_gid) != (0, 0):
            with contextlib.suppress(OSError):  # root replacing a user's file: it stays theirs
                os.chown(tmp, old.st_uid, old.st_gid)
        if durable:
            _fsync_path(tmp)
        os.replace(tmp, real)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"{what}: cannot write '{shown}': {describe_os_error(exc)}; "
                              "the previous file (if any) is unchanged") from None
        raise


def atomic_bytes(path: str | Path, data: bytes, inputs: Iterable[str | Path] = (), what: str = "output",
                 mode: int | None = None, durable: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`); returns ``path``."""
    with atomic_path(path, inputs, what, mode, durable) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC)
        try:
            view = memoryview(data)
            while view:
                n = os.write(fd, view)
                view = view[n:]
        finally:
            os.close(fd)
    return Path(path)


def atomic_text(path: str | Path, text: str, inputs: Iterable[str | Path] = (), what: str = "output") -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_bytes(path, text.encode("utf-8"), inputs, what)


#: Longest wait for another schedgen process's in-place update of the same directory (seconds).
UPDATE_LOCK_TIMEOUT = 120.0


@contextlib.contextmanager
def update_lock(path: str | Path, what: str = "output", timeout: float | None = None) -> Iterator[None]:
    """Hold the advisory lock of ``path``'s directory for a read-modify-write of ``path``.

    Waits (polling) up to ``timeout`` (default :data:`UPDATE_LOCK_TIMEOUT`) for another process's
    update; then :class:`OutputError`. A file system without ``flock`` gets no lock (as before).
    """
    import time

    try:
        import fcntl
    except ImportError:  # not POSIX: no lock (as before)
        yield
        return
    directory = Path(path).resolve().parent
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # the update's own checks report an unusable directory
        yield
        return
    try:
        deadline = time.monotonic() + (UPDATE_LOCK_TIMEOUT if timeout is None else timeout)
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise OutputError(f"{what}: '{path}' is being updated by another schedgen process (its directory "
                                      "stays locked); try again when that one has finished") from None
                time.sleep(0.05)
            except OSError:  # no flock on this file system
                break
        yield
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def atomic_hdf5(path: str | Path, inputs: Iterable[str | Path] = (), what: str = "output",
                base: str | Path | None = None) -> Iterator[Any]:
    """Yield an in-memory ``h5py.File``; on success write it to ``path`` atomically in one piece.

    Parameters
    ----------
    path : str or Path
        File to write.
    inputs : iterable of path
        Files the command reads (``path`` must not be one of them unless it is ``base``).
    what : str
        Message prefix.
    base : str or Path, optional
        Start from a copy of this existing HDF5 file (an in-place update when it is ``path``).
    """
    check_output(path, [i for i in inputs if base is None or not _same(Path(i), Path(base))], what)
    with update_lock(path, what) if base is not None else contextlib.nullcontext():
        yield from _atomic_hdf5(path, inputs, what, base)


def _atomic_hdf5(path: str | Path, inputs: Iterable[str | Path], what: str, base: str | Path | None) -> Iterator[Any]:
    import h5py

    buffer = None
    if base is not None:
        # the bytes, not the file: no HDF5 lock on it, so readers holding it open do not block the update
        try:
            buffer = io.BytesIO(Path(base).read_bytes())
            f = h5py.File(buffer, "r+")
        except OSError as exc:
            raise OutputError(f"{what}: cannot read '{base}' for the update: {describe_os_error(exc)}") from None
    else:
        f = h5py.File(f"{Path(path).name[:80]}.in-memory", "w", driver="core", backing_store=False)
    try:
        yield f
        f.flush()
        image = f.id.get_file_image() if buffer is None else None
    finally:
        f.close()
    if buffer is not None:
        image = buffer.getvalue()
    atomic_bytes(path, image, [i for i in inputs if base is None or not _same(Path(i), Path(base))], what)
