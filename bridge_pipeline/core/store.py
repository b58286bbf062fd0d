"""The artefact store: one folder per inspection, one sub-folder per stage.

Layout::

    <store>/<bridge_id>/<YYYY-MM-DD>/<stage>/...

so an inspection's whole record sits in one folder a bridge owner can archive. All
code reaches the store through :class:`ArtifactStore`; the local-disk implementation
can be replaced by an object store that offers the same three operations.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import errno
import fcntl
import os
import shutil
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol, runtime_checkable

from bridge_pipeline.core.atomic import TMP_MARK, atomic_dir
from bridge_pipeline.core.ids import validate_inspection_key

__all__ = [
    "ArtifactStore",
    "InspectionKey",
    "LocalArtifactStore",
    "StoreBusyError",
    "StoreError",
    "default_store_root",
    "hold_lock",
]

COMPLETE_MARK = "_COMPLETE"
# A stage does not start writing with less free space than this in the store
# ($BRIDGE_PIPELINE_STORE_MIN_FREE_MB overrides it).
DEFAULT_MIN_FREE_MB = 100

_WRITE_ERRORS = {
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is used up",
    errno.EROFS: "the file system is read-only",
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.ENOTDIR: "a file is in the way of a folder",
    errno.EEXIST: "a file is in the way of a folder",
}


class StoreError(RuntimeError):
    """The store cannot take a stage's output (disk full, read-only, no permission)."""


class StoreBusyError(StoreError):
    """Another process is writing the same stage, or processing the same inspection."""


@contextlib.contextmanager
def hold_lock(path: Path, what: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created if missing) or raise at once.

    The holder writes its pid, host and start time into the file, so a refusal says who
    holds it. The kernel drops the lock when the holder's process ends, killed or not,
    so a crash never leaves a stale lock behind. (``flock`` is per host on NFS clients
    older than Linux 2.6.12; on a shared store across hosts, run one daemon.)

    Raises
    ------
    StoreBusyError
        Another process holds the lock; ``what`` names what is busy.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode("utf-8", errors="replace").strip()
            raise StoreBusyError(
                f"{what} is busy: another run holds it ({holder or 'holder unknown'}). Wait "
                "for that run to finish, or cancel it in the Dagster UI, then run this again. "
                "Nothing was changed."
            ) from None
        os.ftruncate(fd, 0)
        stamp = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since {stamp}".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def default_store_root() -> Path:
    """``$BRIDGE_PIPELINE_STORE``, else ``data/store`` under the working directory."""
    return Path(os.environ.get("BRIDGE_PIPELINE_STORE", "data/store")).absolute()


@dataclasses.dataclass(frozen=True, order=True)
class InspectionKey:
    """One inspection: a bridge on a date. Validated on construction."""

    bridge: str
    date: str

    def __post_init__(self) -> None:
        validate_inspection_key(self.bridge, self.date)

    def __str__(self) -> str:
        return f"{self.bridge}/{self.date}"


@runtime_checkable
class ArtifactStore(Protocol):
    """What stages need from storage."""

    def stage_dir(self, key: InspectionKey, stage: str) -> Path:
        """Folder holding the finished output of ``stage`` (may not exist yet)."""

    def has_stage(self, key: InspectionKey, stage: str) -> bool:
        """True only when ``stage`` finished writing for ``key``."""

    def write_stage(
        self, key: InspectionKey, stage: str
    ) -> contextlib.AbstractContextManager[Path]:
        """Yield an empty folder; on clean exit it becomes the stage's output, whole."""


@dataclasses.dataclass(frozen=True)
class LocalArtifactStore:
    """The store on a local (or mounted network) file system."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root).absolute())

    def inspection_dir(self, key: InspectionKey) -> Path:
        return self.root / key.bridge / key.date

    def stage_dir(self, key: InspectionKey, stage: str) -> Path:
        if not stage or "/" in stage or stage.startswith((".", "_")) or TMP_MARK in stage:
            raise ValueError(f"invalid stage name {stage!r}")
        return self.inspection_dir(key) / stage

    def has_stage(self, key: InspectionKey, stage: str) -> bool:
        return (self.stage_dir(key, stage) / COMPLETE_MARK).is_file()

    def inspection_lock(self, key: InspectionKey) -> contextlib.AbstractContextManager[None]:
        """Hold the inspection for one run (``bridge-pipeline process``, a backfill step);
        a second one is refused at once with :class:`StoreBusyError`."""
        return hold_lock(self._lock_path(key, "_inspection"), f"inspection {key}")

    def _lock_path(self, key: InspectionKey, name: str) -> Path:
        # Outside the inspection folders, so an archived inspection holds only its stages
        # (bridge ids never start with '.').
        return self.root / ".locks" / key.bridge / key.date / f"{name}.lock"

    def previous_inspection(
        self, key: InspectionKey, stages: tuple[str, ...] = ()
    ) -> InspectionKey | None:
        """The latest inspection of the same bridge before ``key.date`` whose ``stages``
        all finished; None when there is none (the first inspection of a bridge)."""
        bridge_dir = self.root / key.bridge
        if not bridge_dir.is_dir():
            return None
        earlier = []
        for d in bridge_dir.iterdir():
            if not d.is_dir() or d.name >= key.date:
                continue
            try:
                k = InspectionKey(key.bridge, d.name)
            except ValueError:
                continue  # not an inspection folder
            if all(self.has_stage(k, s) for s in stages):
                earlier.append(k)
        return max(earlier, default=None)

    @contextlib.contextmanager
    def write_stage(self, key: InspectionKey, stage: str) -> Iterator[Path]:
        """Build the stage's output in a temporary folder and swap it in whole.

        The folder gets a ``_COMPLETE`` marker just before the swap; a killed run leaves
        only a ``.partial-*`` folder that readers ignore and the next write cleans up.

        Raises
        ------
        StoreError
            The store cannot be written (full, read-only, no permission, a file in the
            way), before the stage starts or while it writes; nothing of the stage is
            kept and the previous complete output, if any, stays.
        StoreBusyError
            Another process is writing the same stage of the same inspection (a
            ``StoreError``); nothing is touched.
        """
        final = self.stage_dir(key, stage)
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            # One writer per stage: without it a second run's cleanup of partial folders
            # would delete the first run's folder in progress.
            with hold_lock(self._lock_path(key, stage), f"stage {stage!r} of {key}"):
                self._check_free_space(final.parent, key, stage)
                self._clean_partials(final)
                with atomic_dir(final) as tmp:
                    yield tmp
                    (tmp / COMPLETE_MARK).write_text("", encoding="utf-8")
        except OSError as exc:
            if exc.errno not in _WRITE_ERRORS:
                raise
            where = exc.filename or final
            raise StoreError(
                f"cannot write stage {stage!r} of {key} to the store {self.root}: "
                f"{_WRITE_ERRORS[exc.errno]} ({exc.strerror}: {where}). Nothing of this "
                "stage was kept. Free space or fix the store's permissions "
                "($BRIDGE_PIPELINE_STORE), then run the stage again."
            ) from exc

    def _check_free_space(self, folder: Path, key: InspectionKey, stage: str) -> None:
        need_mb = float(os.environ.get("BRIDGE_PIPELINE_STORE_MIN_FREE_MB", DEFAULT_MIN_FREE_MB))
        free_mb = shutil.disk_usage(folder).free / 2**20
        if free_mb < need_mb:
            raise StoreError(
                f"cannot write stage {stage!r} of {key} to the store {self.root}: only "
                f"{free_mb:.0f} MB free, below the {need_mb:.0f} MB a stage may start with "
                "($BRIDGE_PIPELINE_STORE_MIN_FREE_MB). Free space, then run it again."
            )

    @staticmethod
    def _clean_partials(final: Path) -> None:
        if not final.parent.is_dir():
            return
        for p in final.parent.glob(f"{TMP_MARK}*-{final.name}"):
            shutil.rmtree(p, ignore_errors=True)
