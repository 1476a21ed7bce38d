"""Run a campaign: draw, fly, store one row per finished throw, resume where it stopped.

``run_campaign(spec, out_dir, ...)`` is what ``quadrecover campaign`` calls. A fresh
directory gets ``campaign.json`` and an empty store; with ``resume=True`` an existing
campaign continues with exactly the indices 0 … throws−1 not yet in the store (the store's
primary key makes a second copy of a throw impossible). Rows are committed as they arrive,
so an interrupted campaign (Ctrl-C, kill, crash) keeps every stored throw.
"""

from __future__ import annotations

import json
import os
import socket
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from ..config import ConfigError
from .executors import make_executor
from .flight import ThrowFlight
from .spec import (
    SPEC_FILE,
    CampaignSpec,
    read_campaign_json,
    read_spec,
    record_code_change,
    versions,
    write_spec,
)
from .store import STORE_FILE, ResultStore


@dataclass(frozen=True, slots=True)
class CampaignRun:
    out_dir: Path
    spec: CampaignSpec
    executor: str  # "serial", "processes" or "dask"
    workers: int
    flown: int  # throws flown in this call
    stored: int  # rows in the store afterwards
    successes: int  # successful throws in the store
    undecided: int  # throws in the store whose run ended before their judgement fitted
    wall_s: float  # wall time of this call
    throws_per_minute: float  # flown / wall time


LOCK_FILE = "campaign.lock"


class CampaignLock:
    """One writer per campaign folder: ``campaign.lock`` holds the writer's pid, host and
    start time, created exclusively; a second writer is refused with who holds it. A lock
    left by a process that is gone (same host, pid not running) is stale and taken over; an
    unreadable one is refused (it may be another writer's, being written)."""

    def __init__(self, out_dir: Path):
        self.path = Path(out_dir) / LOCK_FILE
        self._mine = False

    def __enter__(self) -> CampaignLock:
        me = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": datetime.now(UTC).isoformat(timespec="seconds"),
        }
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._holder()
                if holder is None:  # being written by another writer right now, or damaged
                    raise ConfigError(
                        f"{self.path} exists but cannot be read; delete it if no campaign runs here"
                    ) from None
                if not self._stale(holder):
                    raise ConfigError(
                        f"{self.path.parent} is in use by pid {holder.get('pid')} on "
                        f"{holder.get('host')} since {holder.get('started')} ({LOCK_FILE}); "
                        "wait for it, or delete the lock if that process is gone"
                    ) from None
                self.path.unlink(missing_ok=True)  # its writer is gone: take it over
                continue
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            self._mine = True
            return self
        raise ConfigError(f"{self.path}: could not take the campaign lock")

    def _holder(self) -> dict | None:
        try:
            d = json.loads(self.path.read_text())
            return d if isinstance(d, dict) else None
        except (OSError, ValueError):
            return None

    @staticmethod
    def _stale(holder: dict) -> bool:
        if holder.get("host") != socket.gethostname():
            return False  # another machine's process: cannot be checked from here
        try:
            os.kill(int(holder.get("pid", -1)), 0)
        except ProcessLookupError:
            return True
        except (PermissionError, ValueError, TypeError, OverflowError):
            return False
        return False

    def __exit__(self, *exc) -> None:
        if self._mine:
            self.path.unlink(missing_ok=True)
            self._mine = False


def prepare(spec: CampaignSpec, out_dir: Path, resume: bool, allow_code_change: bool = False) -> None:
    """Create the campaign directory, or check that the one to resume is the same campaign,
    flown with the same code (package, git commit, libraries) unless ``allow_code_change``,
    which is then recorded in ``campaign.json``."""
    has_spec = (out_dir / SPEC_FILE).is_file()
    if has_spec and not resume:
        raise ConfigError(
            f"{out_dir} already holds a campaign; use --resume to continue it or pick another --out"
        )
    if not has_spec:
        if (out_dir / STORE_FILE).is_file():
            raise ConfigError(f"{out_dir} has a result store but no {SPEC_FILE}; refusing to mix campaigns")
        write_spec(out_dir, spec)
        return
    old = read_spec(out_dir)
    differing = spec.same_campaign(old)
    if differing:
        raise ConfigError(f"--resume: {', '.join(differing)} differ from {out_dir / SPEC_FILE}")
    doc = read_campaign_json(out_dir)
    old_v, now = doc.get("versions", {}), versions()
    changed = [f"{k} {old_v.get(k)!r} -> {now[k]!r}" for k in now if old_v.get(k) != now[k]]
    if changed and not allow_code_change:
        raise ConfigError(
            f"--resume: the code differs from the campaign's ({'; '.join(changed)}); "
            "rows would mix code: pass --allow-code-change to continue anyway (it is recorded)"
        )
    if changed:
        record_code_change(out_dir, doc, now)
    if spec.throws > old.throws:
        write_spec(out_dir, spec)  # a campaign may grow; throw i stays throw i


def run_campaign(
    spec: CampaignSpec,
    out_dir: str | Path,
    *,
    workers: int | None = 1,
    scheduler: str | None = None,
    resume: bool = False,
    fly=None,
    progress: bool = True,
    retry_errors: bool = False,
    allow_code_change: bool = False,
) -> CampaignRun:
    """Fly the throws of `spec` not yet stored in `out_dir`; returns what was done.

    With ``resume``, a stored spec with more throws than `spec` wins (the campaign is
    continued, never shrunk). ``retry_errors`` first deletes the rows of throws whose flight
    raised (outcome "error", e.g. a broken install) so that they are flown again. One
    writer per folder (``CampaignLock``); a resume with other code is refused unless
    ``allow_code_change``.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir} is a file, not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    with CampaignLock(out_dir):
        prepare(spec, out_dir, resume, allow_code_change)
        if resume:
            spec = read_spec(out_dir) if read_spec(out_dir).throws > spec.throws else spec
        fly = ThrowFlight(spec) if fly is None else fly
        store = ResultStore.in_dir(out_dir)
        if retry_errors:
            store.delete_errors()
        done = store.done_indices()
        pending = [i for i in range(spec.throws) if i not in done]
        executor = make_executor(workers, scheduler)
        n_workers = getattr(executor, "workers", 1)
        start = time.perf_counter()
        flown = 0
        bar = _Progress(spec.throws, len(done), store.count_success(), enabled=progress)
        try:
            with bar:
                for row in executor.run(fly, pending):
                    store.append(row)
                    flown += 1
                    bar.advance(int(row.get("success", 0) or 0))
            missing = set(pending) - store.done_indices()
            if missing:  # an executor that silently dropped a throw is a bug, not a result
                raise RuntimeError(
                    f"executor returned no row for {len(missing)} throw(s), e.g. {min(missing)}"
                )
        finally:
            executor.close()
            stored, successes, undecided = store.count(), store.count_success(), store.count_undecided()
            store.close()
        wall = time.perf_counter() - start
        return CampaignRun(
            out_dir=out_dir,
            spec=spec,
            executor=executor.name,
            workers=n_workers,
            flown=flown,
            stored=stored,
            successes=successes,
            undecided=undecided,
            wall_s=wall,
            throws_per_minute=60.0 * flown / wall if wall > 0 else float("nan"),
        )


class _Progress:
    """rich progress bar: throws done, success so far, ETA (silent when disabled)."""

    def __init__(self, total: int, done: int, successes: int, enabled: bool):
        self.total, self.done, self.successes = total, done, successes
        self.enabled = enabled and total > 0
        self._progress = None

    def _text(self) -> str:
        rate = 100.0 * self.successes / self.done if self.done else 0.0
        return f"success {self.successes}/{self.done} ({rate:.1f} %)"

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._progress = Progress(
                TextColumn("throws"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[success]}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
            )
            self._progress.__enter__()
            self._task = self._progress.add_task(
                "campaign", total=self.total, completed=self.done, success=self._text()
            )
        return self

    def advance(self, success: int) -> None:
        self.done += 1
        self.successes += success
        if self._progress is not None:
            self._progress.update(self._task, advance=1, success=self._text())

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)
