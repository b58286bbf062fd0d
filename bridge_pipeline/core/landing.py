"""The landing zone: where drone uploads arrive.

Layout::

    <landing>/<bridge_id>/<YYYY-MM-DD>/      one upload = one inspection flight
        *.jpg | *.jpeg | *.png | *.tif | *.tiff   images (any case, subfolders allowed)
        flight.json                          optional: bridge name, EPSG, operator, UAV, notes
        gcps.csv                             optional: ground control points
        crack_gauges.csv                     optional: crack widths read on site
        _READY                               written last; the upload is complete
        _truth/, _*, .*                      ignored by ingestion (e.g. synthetic ground truth)

``_READY`` may be empty or hold a manifest of ``sha256  filename`` lines (the output of
``sha256sum``); then every file of the upload must be listed and match.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

from bridge_pipeline.core.atomic import TMP_MARK
from bridge_pipeline.core.ids import InvalidIdError, validate_inspection_key

__all__ = [
    "FLIGHT_FILE",
    "IMAGE_SUFFIXES",
    "READY_FILE",
    "Upload",
    "content_hash",
    "default_landing_root",
    "inspect_upload",
    "iter_upload_dirs",
    "list_upload_files",
    "read_flight_json",
    "sha256_file",
    "write_ready",
]

READY_FILE = "_READY"
FLIGHT_FILE = "flight.json"
IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".tif", ".tiff"})
_FLIGHT_KEYS = {"bridge_name", "epsg", "operator", "uav", "notes"}


def default_landing_root() -> Path:
    """``$BRIDGE_PIPELINE_LANDING``, else ``data/landing`` under the working directory."""
    return Path(os.environ.get("BRIDGE_PIPELINE_LANDING", "data/landing")).absolute()


def sha256_file(path: Path, *, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def _ignored(name: str) -> bool:
    return name.startswith(("_", ".")) or TMP_MARK in name


def list_upload_files(upload_dir: Path) -> list[str]:
    """Relative POSIX paths of the upload's content files (markers and ``_*`` excluded)."""
    out: list[str] = []
    for dirpath, dirnames, filenames in os.walk(upload_dir):
        dirnames[:] = sorted(d for d in dirnames if not _ignored(d))
        rel = Path(dirpath).relative_to(upload_dir)
        out.extend((rel / f).as_posix() for f in filenames if not _ignored(f))
    return sorted(out)


def is_image_name(name: str) -> bool:
    return Path(name).suffix.lower() in IMAGE_SUFFIXES


def content_hash(file_hashes: dict[str, str]) -> str:
    """One sha256 over the (relative path, sha256) pairs of an upload's files."""
    h = hashlib.sha256()
    for rel in sorted(file_hashes):
        h.update(f"{rel}\t{file_hashes[rel]}\n".encode())
    return h.hexdigest()


def _parse_manifest(text: str) -> dict[str, str]:
    manifest: dict[str, str] = {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split(None, 1)
        if len(parts) != 2 or len(parts[0]) != 64:
            raise ValueError(f"_READY line {n} is not 'sha256  filename': {raw!r}")
        digest, name = parts
        manifest[name.lstrip("*").strip()] = digest.lower()
    return manifest


def read_flight_json(path: Path) -> dict[str, Any]:
    """Read and check ``flight.json``; raise ``ValueError`` saying what is wrong."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path.name} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(
            f"{path.name} must hold a JSON object with keys like {sorted(_FLIGHT_KEYS)}"
        )
    epsg = data.get("epsg")
    if epsg is not None and (not isinstance(epsg, int) or isinstance(epsg, bool) or epsg <= 0):
        raise ValueError(f"{path.name}: 'epsg' must be a positive integer EPSG code, got {epsg!r}")
    return data


@dataclasses.dataclass(frozen=True)
class Upload:
    """What is known about one upload folder."""

    path: Path
    bridge: str
    date: str
    state: Literal["ready", "incomplete", "invalid"]
    reason: str = ""
    files: tuple[str, ...] = ()
    file_hashes: dict[str, str] = dataclasses.field(default_factory=dict)
    content_hash: str = ""
    flight: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def images(self) -> tuple[str, ...]:
        return tuple(f for f in self.files if is_image_name(f))

    @property
    def run_key(self) -> str:
        """Stable per content: a changed re-upload gets a new key, an unchanged one does not."""
        return f"{self.bridge}|{self.date}|{self.content_hash[:16]}"


def inspect_upload(upload_dir: Path, *, hash_files: bool = True) -> Upload:
    """Classify an upload folder as ready, incomplete (wait) or invalid (say why).

    Never raises for a bad upload; the reason says what the uploader should fix.
    """
    upload_dir = Path(upload_dir)
    bridge, date = upload_dir.parent.name, upload_dir.name
    base = {"path": upload_dir, "bridge": bridge, "date": date}
    try:
        validate_inspection_key(bridge, date)
    except InvalidIdError as exc:
        return Upload(**base, state="invalid", reason=str(exc))
    ready = upload_dir / READY_FILE
    if not ready.is_file():
        return Upload(**base, state="incomplete", reason=f"no {READY_FILE} file yet")
    files = list_upload_files(upload_dir)
    if not any(is_image_name(f) for f in files):
        return Upload(
            **base,
            state="invalid",
            reason=f"no images (expected {', '.join(sorted(IMAGE_SUFFIXES))} files)",
            files=tuple(files),
        )
    flight: dict[str, Any] = {}
    if FLIGHT_FILE in files:
        try:
            flight = read_flight_json(upload_dir / FLIGHT_FILE)
        except ValueError as exc:
            return Upload(**base, state="invalid", reason=str(exc), files=tuple(files))
    try:
        manifest = _parse_manifest(ready.read_text(encoding="utf-8", errors="replace"))
    except ValueError as exc:
        return Upload(**base, state="invalid", reason=str(exc), files=tuple(files))
    if manifest:
        missing = sorted(set(manifest) - set(files))
        unlisted = sorted(set(files) - set(manifest))
        if missing or unlisted:
            parts = []
            if missing:
                parts.append(f"listed in {READY_FILE} but absent: {', '.join(missing[:5])}")
            if unlisted:
                parts.append(f"present but not in {READY_FILE}: {', '.join(unlisted[:5])}")
            return Upload(
                **base,
                state="invalid",
                reason="manifest mismatch; " + "; ".join(parts),
                files=tuple(files),
            )
    hashes: dict[str, str] = {}
    if hash_files or manifest:
        for rel in files:
            hashes[rel] = sha256_file(upload_dir / rel)
        bad = sorted(rel for rel, digest in manifest.items() if hashes.get(rel) != digest)
        if bad:
            return Upload(
                **base,
                state="invalid",
                reason=f"manifest mismatch; sha256 differs for {', '.join(bad[:5])}"
                + (f" and {len(bad) - 5} more" if len(bad) > 5 else "")
                + " (partial or corrupted transfer: upload again)",
                files=tuple(files),
            )
    return Upload(
        **base,
        state="ready",
        files=tuple(files),
        file_hashes=hashes,
        content_hash=content_hash(hashes) if hashes else "",
        flight=flight,
    )


def iter_upload_dirs(landing_root: Path, *, modified_after: float | None = None) -> Iterator[Path]:
    """Yield ``<bridge>/<date>`` folders, pruned by modification time.

    With ``modified_after`` (a POSIX timestamp) only bridge folders whose own mtime is
    newer are listed, and within them only upload folders newer than it: creating a
    date folder touches its bridge folder, and writing ``_READY`` (or any top-level
    file) touches the upload folder. The cost is one ``stat`` per bridge plus the
    changed bridges' dates, not one per registered inspection.
    """
    landing_root = Path(landing_root)
    if not landing_root.is_dir():
        return
    with os.scandir(landing_root) as bridges:
        bridge_entries = sorted(
            (e for e in bridges if e.is_dir(follow_symlinks=False) and not _ignored(e.name)),
            key=lambda e: e.name,
        )
    for b in bridge_entries:
        if modified_after is not None and b.stat(follow_symlinks=False).st_mtime <= modified_after:
            continue
        with os.scandir(b.path) as dates:
            date_entries = sorted(
                (e for e in dates if e.is_dir(follow_symlinks=False) and not _ignored(e.name)),
                key=lambda e: e.name,
            )
        for d in date_entries:
            if (
                modified_after is not None
                and d.stat(follow_symlinks=False).st_mtime <= modified_after
            ):
                continue
            yield Path(d.path)


def write_ready(upload_dir: Path, *, manifest: bool = True) -> Path:
    """Mark an upload complete (used by the synthetic generator and by uploaders' tools).

    With ``manifest`` the file lists the sha256 of every content file.
    """
    upload_dir = Path(upload_dir)
    lines = []
    if manifest:
        lines = [f"{sha256_file(upload_dir / rel)}  {rel}" for rel in list_upload_files(upload_dir)]
    tmp = upload_dir / f"{TMP_MARK}{READY_FILE}"
    tmp.write_text("\n".join(lines) + ("\n" if lines else ""), encoding="utf-8")
    os.replace(tmp, upload_dir / READY_FILE)
    return upload_dir / READY_FILE
