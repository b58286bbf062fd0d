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
import errno
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol, runtime_checkable

from bridge_pipeline.core.atomic import TMP_MARK, atomic_dir
from bridge_pipeline.core.ids import validate_inspection_key

__all__ = [
    "ArtifactStore",
    "InspectionKey",
    "LocalArtifactStore",
    "StoreError",
    "default_store_root",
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
        """
        final = self.stage_dir(key, stage)
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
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
