"""A bench run's output folder (``--out``): made, checked and locked before the first trial.

Invariants while a run holds the folder:
- one run at a time: an exclusive ``flock`` on ``.escp_lock`` (holding the run's pid) is held for
  the whole run, so that a second run (``--resume`` or ``--overwrite`` too) is refused instead of
  running trials twice or mixing two runs' files;
- ``results.jsonl`` holds one record per line, each (method, trial) once: a resumed run reads
  the finished records, skips a torn or foreign line with a warning naming it, keeps the first of
  duplicates, and rewrites the file without what it dropped; the next record starts on a line of
  its own.
"""

from __future__ import annotations

import fcntl
import json
import os
import sys
from pathlib import Path
from typing import Optional

OUTPUT_FILES = ("results.jsonl", "results.json", "summary.json", "summary.md", "summary.png", "settings.json")
LOCK_FILE = ".escp_lock"


class RunFolderLock:
    """The exclusive lock of an output folder, held until ``release`` (or the process ends)."""

    def __init__(self, folder: Path):
        self.path = folder / LOCK_FILE
        self._fd: Optional[int] = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(self._fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(self._fd)
            self._fd = None
            raise ValueError(
                f"another run (pid {holder}) is writing there: wait for it to end or give another --out"
            ) from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, str(os.getpid()).encode(), 0)

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def _number(value, optional: bool) -> bool:
    return (value is None and optional) or (isinstance(value, (int, float)) and not isinstance(value, bool))


# the fields the summary reads: required (name, type) and, when present, of the type below
_REQUIRED = (("method", str), ("trial", int), ("success", bool), ("solve_time_s", float))
_OPTIONAL_NUMBERS = ("cost", "iterations", "manifold_error", "build_time_s", "min_signed_distance")


def _is_record(value) -> bool:
    """A trial record as the harness writes it: every field the summary reads present and of its
    type (a hand-edited or foreign line is not one, and its trial runs again)."""
    if not isinstance(value, dict):
        return False
    for name, kind in _REQUIRED:
        v = value.get(name)
        if kind is float:
            if not _number(v, optional=False):
                return False
        elif not isinstance(v, kind) or (kind is int and isinstance(v, bool)):
            return False
    return all(_number(value.get(name), optional=True) for name in _OPTIONAL_NUMBERS)


def read_records(stream: Path, warn=None) -> list[dict]:
    """The finished records of ``stream``: torn, non-record and duplicate lines (same method and
    trial as an earlier line) are dropped, each with a warning naming its line; if any was, the file
    is rewritten without them. The file then ends with a newline."""
    warn = warn or (lambda msg: print(f"warning: {msg}", file=sys.stderr))
    text = stream.read_text(errors="replace")
    records, seen, dropped = [], set(), 0
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            value = json.loads(line)
        except json.JSONDecodeError:
            value = None
        if not _is_record(value):
            warn(
                f"{stream} line {n} is not a whole trial record (cut short by a kill, or edited: a field missing "
                "or of the wrong type): skipped, that trial runs again"
            )
            dropped += 1
            continue
        key = (value["method"], value["trial"])
        if key in seen:
            warn(f"{stream} line {n} repeats trial {value['trial']} of {value['method']}: the first is kept")
            dropped += 1
            continue
        seen.add(key)
        records.append(value)
    if dropped:
        tmp = stream.with_suffix(".jsonl.tmp")
        tmp.write_text("".join(json.dumps(r, default=float) + "\n" for r in records))
        tmp.replace(stream)
    elif text and not text.endswith("\n"):
        with open(stream, "a") as f:
            f.write("\n")
    return records


def prepare_output(
    out: os.PathLike, settings: dict, resume: bool = False, overwrite: bool = False
) -> tuple[Path, list[dict], RunFolderLock]:
    """Make, lock and check the output folder before any trial: (the results.jsonl to stream to, the
    records to resume from, the folder's lock, to release when the run ends). A folder that holds
    results is refused unless ``resume`` (same settings: its finished trials are kept and skipped)
    or ``overwrite`` (they are removed); one another run holds is refused either way."""
    if resume and overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    if not str(out).strip():
        raise ValueError("give a folder for the results (an empty name would write into the current folder)")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError("is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"the folder cannot be made ({exc.strerror or exc})") from None
    probe = out / ".escp_write_check"
    probe.write_text("")  # an unwritable folder fails here, before the first trial
    probe.unlink()
    lock = RunFolderLock(out)
    try:
        stream, done = _check(out, settings, resume, overwrite)
    except BaseException:
        lock.release()
        raise
    return stream, done, lock


def _check(out: Path, settings: dict, resume: bool, overwrite: bool) -> tuple[Path, list[dict]]:
    stream, saved = out / "results.jsonl", out / "settings.json"
    held = [f for f in OUTPUT_FILES if (out / f).exists()]
    done: list[dict] = []
    if held and not (resume or overwrite):
        raise ValueError(
            f"holds the results of a run ({', '.join(held)}): give --resume to continue it or --overwrite to replace it"
        )
    if overwrite:
        for f in held:
            (out / f).unlink()
    if resume and held:
        try:
            before = json.loads(saved.read_text()) if saved.exists() else None
        except json.JSONDecodeError:
            before = "unreadable"
        if before != settings:
            raise ValueError(f"--resume: the run there had the settings {before}, not {settings}")
        if not stream.exists():
            raise ValueError(
                "--resume: the run there has its settings but no results.jsonl (deleted?): give --overwrite to run "
                "every trial again"
            )
        done = read_records(stream)
    saved.write_text(json.dumps(settings))
    stream.touch()  # from the start, so that a resume can tell a run without records from a deleted stream
    return stream, done
