"""Outputs whole or absent: write to a temporary sibling, then rename into place.

A file is written to a hidden temporary file next to it (``.<name>.tmp-<pid>-<random><suffix>``)
that replaces it only when complete; a folder of outputs is written into a hidden temporary
sibling folder (``.<name>.tmp-<pid>-<random>``) that is renamed into place at the end, replacing
an earlier output folder only then. An interruption (Ctrl-C, SIGTERM, an error) removes the
temporaries; those of a killed process (SIGKILL, power loss) are removed by the next write of
the same output once their process is gone. Files get the mode a plain ``open`` would give them
(``0666`` less the umask, usually ``0644``), folders ``0777`` less the umask.

An output that cannot be written (an existing folder where a file belongs or the reverse, a
device such as ``/dev/null``, a read-only folder, a full disk, a name too long) is an
:class:`~aerowrench.errors.OutputError` naming the path and the reason.
"""

from __future__ import annotations

import errno as _errno
import hashlib
import json
import math
import os
import re
import shutil
import signal
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .errors import OutputError

__all__ = ["atomic_path", "atomic_dir", "check_output_file", "check_output_dir", "write_json",
           "write_text", "write_frame", "file_mode", "clean_stale"]

_TMP_RE = re.compile(r"^\.(?P<stem>.+)\.(?P<kind>tmp|old)-(?P<pid>\d+)-")


def _umask() -> int:
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)  # pragma: no cover - systems without /proc
    os.umask(old)
    return old


def file_mode() -> int:
    """The mode of a new file: ``0o666`` less the process umask (what ``open`` gives)."""
    return 0o666 & ~_umask()


def _dir_mode() -> int:
    return 0o777 & ~_umask()


def _stem(name: str) -> str:
    """The name inside temporary names: the name itself, or a short form with a hash if long."""
    if len(name.encode()) <= 96:
        return name
    h = hashlib.sha1(name.encode("utf-8", "surrogateescape")).hexdigest()[:12]
    return name.encode()[:48].decode("utf-8", "ignore") + "~" + h


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:  # pragma: no cover - e.g. pid out of range
        return False
    return True


def _remove(p: Path) -> None:
    try:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    except OSError:
        pass


def clean_stale(path: str | Path) -> list[Path]:
    """Remove the temporaries of ``path`` left by processes that no longer run; returns them.

    An earlier output folder set aside by a process killed while renaming (``.<name>.old-<pid>-*``)
    is put back when ``path`` itself is missing.
    """
    path = Path(path)
    parent = path.parent
    stem = _stem(path.name)
    removed = []
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return removed
    for e in entries:
        m = _TMP_RE.match(e.name)
        if not m or m["stem"] != stem or _pid_alive(int(m["pid"])):
            continue
        p = Path(e.path)
        if m["kind"] == "old" and (p / "d").is_dir() and not os.path.lexists(path):
            try:
                os.rename(p / "d", path)
            except OSError:
                pass
        _remove(p)
        removed.append(p)
    return removed


def _name_max(d: Path) -> int:
    try:
        return os.pathconf(d, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):  # pragma: no cover
        return 255


def _existing_ancestor(p: Path) -> Path:
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _check_names(path: Path) -> None:
    anc = _existing_ancestor(path.parent)
    nmax = _name_max(anc if anc.is_dir() else Path("."))
    for part in path.parts:
        if len(os.fsencode(part)) > nmax:
            raise OutputError(str(path), f"a name in it is longer than {nmax} bytes "
                                         f"({len(os.fsencode(part))})", _errno.ENAMETOOLONG)
    if anc != path.parent and not anc.is_dir():
        raise OutputError(str(path), f"{anc} is not a folder", _errno.ENOTDIR)
    if not os.access(anc, os.W_OK | os.X_OK):
        raise OutputError(str(path), f"cannot write in {anc}: permission denied (or read-only)",
                          _errno.EACCES)


def _os_error(path, e: OSError) -> OutputError:
    if isinstance(e, OutputError):
        return e
    reason = e.strerror or str(e) or type(e).__name__
    return OutputError(str(path), f"cannot write: {reason}", e.errno)


def check_output_file(path: str | Path) -> Path:
    """Refuse, before any work, a file output that cannot be written; returns the path.

    An existing folder, device or other non-regular file, a name longer than the file system
    allows, or a folder without write permission is an :class:`OutputError`.
    """
    path = Path(path)
    if os.path.isdir(path):
        raise OutputError(str(path), "is a folder; give a file name", _errno.EISDIR)
    if os.path.lexists(path) and not os.path.islink(path) and not stat.S_ISREG(os.lstat(path).st_mode):
        raise OutputError(str(path), "exists and is not a regular file", _errno.EEXIST)
    _check_names(path)
    return path


def _mkparents(d: Path) -> list[Path]:
    """``mkdir -p d``; returns the folders it created (outermost first)."""
    made = []
    q = d
    todo = []
    while not q.exists() and q != q.parent:
        todo.append(q)
        q = q.parent
    for q in reversed(todo):
        try:
            q.mkdir()
            made.append(q)
        except FileExistsError:
            pass
        except OSError as e:
            _rmdirs(made)
            raise _os_error(q, e) from None
    return made


def _rmdirs(made: list[Path]) -> None:
    for q in reversed(made):
        try:
            q.rmdir()
        except OSError:
            pass


@contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path next to ``path``; on success it replaces ``path`` (mode as ``open``).

    Raises
    ------
    OutputError
        ``path`` is a folder or a device, its folder is not writable, the disk is full, ...
    """
    path = Path(path)
    check_output_file(path)
    made = _mkparents(path.parent)
    clean_stale(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{_stem(path.name)}.tmp-{os.getpid()}-",
                                   suffix=path.suffix or ".tmp", dir=path.parent)
        os.close(fd)
    except OSError as e:
        _rmdirs(made)
        raise _os_error(path, e) from None
    try:
        yield Path(tmp)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        _rmdirs(made)
        if isinstance(e, OSError):
            raise _os_error(path, e) from None
        raise


#: The file an output folder written by :func:`atomic_dir` carries: the names of what was written in it.
MANIFEST = ".aerowrench-output.json"


def _listing(d: Path) -> set[str] | None:
    """Relative paths of the files under ``d`` (None: a link, or unreadable)."""
    out = set()
    for root, dirs, files in os.walk(d):
        for name in dirs + files:
            p = Path(root) / name
            if p.is_symlink():
                return None
            if p.is_file():
                out.add(p.relative_to(d).as_posix())
    return out


def _replaceable(d: Path) -> bool:
    """Whether an existing folder may be replaced: empty, or an earlier aerowrench output folder whose
    files are all ones it wrote (its manifest lists them). A file the tool did not write -- a user's
    notes, a thesis -- is never deleted, whatever its name."""
    try:
        names = {e.name for e in os.scandir(d)} - {n for n in os.listdir(d) if _TMP_RE.match(n)}
    except OSError:
        return False
    if not names:
        return True
    if MANIFEST not in names:
        return False
    try:
        written = set(json.loads((d / MANIFEST).read_text(encoding="utf-8"))["files"])
        present = _listing(d)
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return present is not None and present - {MANIFEST} <= written


def _write_manifest(tmp: Path) -> None:
    files = sorted((_listing(tmp) or set()) - {MANIFEST})
    with open(tmp / MANIFEST, "w", encoding="utf-8") as fh:
        json.dump({"written_by": "aerowrench", "files": files}, fh, indent=1)
    os.chmod(tmp / MANIFEST, file_mode())


class _Blocked:
    """SIGINT and SIGTERM held back (delivered after) while a folder is renamed into place."""

    def __enter__(self):
        self.ok = hasattr(signal, "pthread_sigmask")
        if self.ok:
            self.old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        return self

    def __exit__(self, *exc):
        if self.ok:
            signal.pthread_sigmask(signal.SIG_SETMASK, self.old)
        return False


def check_output_dir(path: str | Path, what: str = "--out") -> Path:
    """Refuse, before any work, an output folder that cannot be written (or must not be replaced).

    An existing file, device or symbolic link, a folder holding anything but aerowrench outputs,
    a name longer than the file system allows or a parent without write permission is an
    :class:`OutputError`; returns the path.
    """
    path = Path(path)
    if path.name in ("", ".."):  # "." or "a/..": the folder by its own name
        path = Path(os.path.abspath(path))
    if os.path.lexists(path):
        if os.path.islink(path):
            raise OutputError(str(path), f"is a symbolic link; give the output folder ({what}) itself",
                              _errno.EEXIST)
        if not path.is_dir():
            raise OutputError(str(path), f"exists and is not a folder ({what} names an output folder)",
                              _errno.ENOTDIR)
        if not _replaceable(path):
            raise OutputError(str(path), "is not empty and not an earlier aerowrench output folder (it "
                                         "holds files the tool did not write, which it will not delete); "
                                         f"give a new or empty folder as {what}", _errno.EEXIST)
    _check_names(path)
    return path


@contextmanager
def atomic_dir(path: str | Path, what: str = "--out"):
    """Yield a temporary sibling folder of ``path``; on success it is renamed to ``path``.

    The temporary folder is created at once, so an output that cannot be written fails before
    any work. An existing ``path`` is replaced only after success, and only if it is empty or
    holds nothing but aerowrench outputs (else an :class:`OutputError`). On any error or
    interruption the temporary folder is removed and ``path`` is left as it was.
    """
    path = check_output_dir(path, what)
    made = _mkparents(path.parent)
    clean_stale(path)
    prefix = f".{_stem(path.name)}.tmp-{os.getpid()}-"
    try:
        tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=path.parent))
        os.chmod(tmp, _dir_mode())
    except OSError as e:
        _rmdirs(made)
        raise _os_error(path, e) from None
    old = None
    try:
        yield tmp
        _write_manifest(tmp)
        with _Blocked():
            if os.path.lexists(path):
                old = Path(tempfile.mkdtemp(prefix=f".{_stem(path.name)}.old-{os.getpid()}-",
                                            dir=path.parent))
                os.rename(path, old / "d")
            try:
                os.rename(tmp, path)
            except BaseException:
                if old is not None:
                    os.rename(old / "d", path)
                raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException as e:
        if old is not None and old.exists() and not os.path.lexists(path):
            try:
                os.rename(old / "d", path)
            except OSError:
                pass
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        shutil.rmtree(tmp, ignore_errors=True)
        _rmdirs(made)
        if isinstance(e, OSError):
            raise _in_target(e, tmp, path) from None
        raise


def _in_target(e: OSError, tmp: Path, path: Path) -> OutputError:
    """An OS error on a file of the temporary folder, told of the final path."""
    p = getattr(e, "path", None) or e.filename
    if p is not None:
        try:
            rel = Path(os.fsdecode(p)).relative_to(tmp)
            p = path / rel
        except ValueError:
            pass
    err = _os_error(p if p is not None else path, e)
    if isinstance(e, OutputError) and p is not None:
        err = OutputError(str(p), e.reason, e.errno_code)
    return err


def _clean(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None if math.isnan(o) else ("inf" if o > 0 else "-inf")
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_clean(v) for v in o]
    if hasattr(o, "item"):
        return _clean(o.item())
    return o


def write_json(path: str | Path, obj) -> Path:
    """JSON with NaN as null and infinities as strings (strict JSON), written atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(_clean(obj), indent=2, sort_keys=False) + "\n", encoding="utf-8")
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    """A text file, written atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_frame(df, path: str | Path) -> Path:
    """A DataFrame as Parquet or CSV (by suffix; CSV with 17 significant digits, exact), atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        if path.suffix == ".parquet":
            df.to_parquet(tmp, index=False, row_group_size=65_536)  # streamable by row group
        else:
            df.to_csv(tmp, index=False, float_format="%.17g")
    return path
