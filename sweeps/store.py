"""One results directory (--out): its lock, its manifest and its append-only CSV tables, with resume.

    store = Store.open(args.out, "sweep", resolved)   # before any compiling; UsageError if in use
    done = store.table("results.csv", header)          # complete rows already there (resume)
    store.append("results.csv", [cells, ...])          # whole lines, flushed and fsync'ed
    store.write_manifest({...})                        # manifest.json: {"resolved": ..., ...}
    write_csv(path, header, rows); read_csv(path)      # a whole table at once; read one back

This module is the one CSV writer and reader of the project (the csv module: a cell holding
a comma or a quote is quoted), and every reader checks that each line has the header's
number of fields.

Rules, the same for every command:

* --out is a directory, created if needed; a path that exists as a file is a UsageError
  before any work.
* While a command writes a directory it holds an exclusive lock on DIR/.lock
  (`fcntl.flock`): a second command into the same directory exits 2 naming the holder
  (pid, host, command, start). The operating system drops the lock when the holder dies,
  so after a crash or `kill -9` a rerun takes it and resumes. A command that ends removes
  the file (unlinked while still locked; a process that opened it before then finds the
  path no longer names its file and locks the path's new file instead).
* A directory whose manifest records other settings (`resolved`) is refused; one with a
  table but no readable manifest too. Resume keeps the complete lines of each table (a
  half-written last line is cut off), so a resumed run never repeats or loses a row.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import math
import os
import socket
import time
from pathlib import Path

import numpy as np

from .errors import UsageError
from .output import check_out, command_line, write_json  # noqa: F401  (check_out: re-exported)

LOCK = ".lock"


def cell(x) -> str:
    """A CSV cell: true/false for flags, shortest round-trip repr for floats (nan, inf, -inf), "" for None."""
    if x is None:
        return ""
    if isinstance(x, (bool, np.bool_)):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, str):
        return x
    v = float(x)
    return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))


def _line(values) -> str:
    """One CSV line (cells of `cell`, quoted where they hold a comma or a quote), newline included."""
    cells = [cell(x) for x in values]
    if any("\n" in c or "\r" in c for c in cells):
        raise ValueError(f"a CSV cell holds a line break: {cells}")
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


def _rows(lines, where) -> list:
    """The fields of each line (one row per line), a UsageError where a line's count differs from the first's."""
    rows = [next(csv.reader([l]), []) for l in lines]
    for i, r in enumerate(rows[1:], 2):
        if len(r) != len(rows[0]):
            raise UsageError(f"{where}: line {i} has {len(r)} fields, its header {len(rows[0])}")
    return rows


def write_csv(path, header, rows) -> None:
    """A whole CSV table (header, then rows of values) written atomically."""
    _write_atomic(Path(path), _line(header) + "".join(_line(r) for r in rows))


def read_csv(path) -> list:
    """A CSV table as {column: text} per row; UsageError where a line has another number of fields."""
    lines = Path(path).read_text().splitlines()
    if not lines:
        return []
    header, *rows = _rows(lines, path)
    return [dict(zip(header, r)) for r in rows]


def process_out(out) -> Path:
    """--out, or on a process > 0 of a distributed run (`jax.distributed`) a scratch folder
    below it: every process computes every row (fetch gathers them), process 0 owns --out."""
    import jax
    path = Path(out)
    if jax.process_count() > 1 and jax.process_index() > 0:
        path = path / f".process-{jax.process_index()}"
    return path


def _same(a, b) -> bool:
    norm = lambda x: json.loads(json.dumps(x, default=str))
    return norm(a) == norm(b)


class Store:
    """An open, locked results directory (see the module docstring)."""

    def __init__(self, path: Path, command: str, resolved, lock_fd: int, previous, created: bool = False):
        self.path, self.command, self.resolved = path, command, resolved
        self._lock_fd = lock_fd
        self.previous = previous        # the manifest found in the directory, or None
        self._created = created         # this run made the directory (removed if it fails before writing)

    @classmethod
    def open(cls, out, command: str, resolved=None) -> "Store":
        """Lock `out` (created) for `command` ("sweep", ...); refuse another run's directory."""
        path = check_out(out)
        created = not path.exists()
        fd = _lock(path, command)
        try:
            previous = None
            man = path / "manifest.json"
            if man.exists():
                try:
                    previous = json.loads(man.read_text())
                except json.JSONDecodeError:
                    previous = {}
            return cls(path, command, resolved, fd, previous, created)
        except BaseException:
            _unlock(path, fd)
            raise

    def same_run(self) -> bool:
        """Whether the directory's manifest records this run's settings."""
        return self.previous is not None and _same(self.previous.get("resolved"), self.resolved)

    def table(self, name: str, header: list, keep: int | None = None) -> int:
        """Open table `name` for appending: the number of complete data rows kept from an
        identical earlier run (at most `keep` when given), 0 for a new table (header written).
        A table of another run, or with another header, is a UsageError."""
        f = self.path / name
        if not f.exists() or f.stat().st_size == 0:
            _write_atomic(f, _line(header))
            return 0
        if self.previous is None:
            raise UsageError(f"{self.path}: {name} without a readable manifest.json; use a new --out directory")
        if not self.same_run():
            raise UsageError(f"{self.path} holds a {self.command} run with other settings; "
                             "use a new --out directory (or delete it)")
        data = f.read_bytes()
        lines = data[: data.rfind(b"\n") + 1].decode().splitlines()   # a half-written last line is dropped
        if not lines or next(csv.reader(lines[:1])) != [cell(c) for c in header]:
            raise UsageError(f"{f}: its columns differ from this run's; use a new --out directory")
        lines = lines if keep is None else lines[: 1 + keep]
        _rows(lines, f)
        text = "".join(l + "\n" for l in lines)
        if data != text.encode():
            _write_atomic(f, text)
        return len(lines) - 1

    def append(self, name: str, rows) -> None:
        """Append whole lines (each row a list of values), then fsync."""
        text = "".join(_line(r) for r in rows)
        if not text:
            return
        with open(self.path / name, "a") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())

    def write_manifest(self, data: dict) -> dict:
        """manifest.json: the command line, `resolved`, then `data` (written atomically)."""
        resolved = {} if self.resolved is None else {"resolved": self.resolved}
        manifest = {"command": command_line(), **resolved, **data}
        write_json(self.path / "manifest.json", manifest)
        return manifest

    def close(self) -> None:
        """Remove the lock file and release the lock."""
        if self._lock_fd is not None:
            _unlock(self.path, self._lock_fd)
            self._lock_fd = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        """Remove the lock; a run that failed in a directory it made, before writing anything
        into it, leaves no directory behind."""
        self.close()
        if exc_type is not None and self._created and not any(self.path.iterdir()):
            self.path.rmdir()


def _write_atomic(f: Path, text: str) -> None:
    tmp = f.with_name(f.name + ".tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    tmp.replace(f)


def _is_path_of(fd: int, path: Path) -> bool:
    """Whether `path` still names the file open as `fd`."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


def _unlock(path: Path, fd: int) -> None:
    """Remove path/.lock while holding its flock, then release it (see `_lock`)."""
    if _is_path_of(fd, path / LOCK):
        (path / LOCK).unlink()
    os.close(fd)


def _lock(path: Path, command: str) -> int:
    """An exclusive flock on path/.lock, with the holder written in it; UsageError naming the holder.
    A lock taken on a file its holder has since unlinked (`_unlock`) is dropped and taken again
    on the path's new file, so two processes never both hold the directory."""
    while True:
        path.mkdir(parents=True, exist_ok=True)          # again, if a failed run removed it
        fd = os.open(path / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
            except (ValueError, OSError):
                holder = {}
            os.close(fd)
            who = (f"'{holder.get('command', 'uvms')}' (pid {holder.get('pid', '?')} on {holder.get('host', '?')}, "
                   f"since {holder.get('since', '?')})")
            raise UsageError(f"--out {path} is in use by {who}; wait for it to finish or use another --out") from None
        if _is_path_of(fd, path / LOCK):
            break
        os.close(fd)
    info = {"command": command_line(), "pid": os.getpid(),
            "host": socket.gethostname(), "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps(info).encode(), 0)
    return fd
