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

Nothing outside the upload folder is ever read: symbolic links (to files or folders, and
an upload or bridge folder that is itself a link) and special files (FIFOs, devices,
sockets) refuse the upload with the file named, and files are opened one path component
at a time without following links. Side files (``flight.json``, ``gcps.csv``,
``crack_gauges.csv``, ``_READY``) have a size cap and are checked here, so a bad one
refuses the upload before any stage runs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import hashlib
import importlib
import json
import os
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

from bridge_pipeline.core.atomic import TMP_MARK
from bridge_pipeline.core.ids import InvalidIdError, validate_inspection_key
from bridge_pipeline.core.layout import (
    IMAGE_SUFFIXES,
    UPLOAD_FLIGHT_FILE,
    UPLOAD_GAUGES_FILE,
    UPLOAD_GCPS_FILE,
    UPLOAD_READY_FILE,
)

__all__ = [
    "FLIGHT_FILE",
    "IMAGE_SUFFIXES",
    "READY_FILE",
    "UnsafeFileError",
    "Upload",
    "content_hash",
    "default_landing_root",
    "inspect_upload",
    "iter_upload_dirs",
    "link_refusal",
    "list_upload_files",
    "open_upload_file",
    "read_flight_json",
    "sha256_file",
    "sha256_upload_file",
    "write_ready",
]

READY_FILE = UPLOAD_READY_FILE
FLIGHT_FILE = UPLOAD_FLIGHT_FILE
_FLIGHT_KEYS = {"bridge_name", "epsg", "operator", "uav", "notes"}
# Size caps for the small files an upload carries (bytes). A real flight.json is a few
# hundred bytes; a manifest line is about 100 bytes, so 8 MB lists some 80,000 files.
MAX_FLIGHT_JSON_BYTES = 1 << 20
MAX_READY_BYTES = 8 << 20
MAX_SIDE_FILE_BYTES = 16 << 20
# Side files checked at ingest by the reader the stage that uses them calls later
# (module, function; the function takes a path and raises ValueError saying what is
# wrong). Imported only when the file is present.
SIDE_FILE_CHECKS: dict[str, tuple[str, str]] = {
    UPLOAD_GCPS_FILE: ("bridge_pipeline.reconstruction.gcps", "read_gcps_csv"),
    UPLOAD_GAUGES_FILE: ("bridge_pipeline.mapping.gauges", "read_crack_gauges"),
}
_OPEN_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
_DIR_FLAGS = os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_DIRECTORY", 0)


class UnsafeFileError(OSError):
    """A path in an upload that is a link or a special file, or that leaves the upload."""


def default_landing_root() -> Path:
    """``$BRIDGE_PIPELINE_LANDING``, else ``data/landing`` under the working directory."""
    return Path(os.environ.get("BRIDGE_PIPELINE_LANDING", "data/landing")).absolute()


def _kind(mode: int) -> str:
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device file"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISDIR(mode):
        return "a folder"
    return "not a regular file"


@contextlib.contextmanager
def open_upload_file(upload_dir: Path, rel: str) -> Iterator[tuple[int, os.stat_result]]:
    """Open ``upload_dir / rel`` for reading without following any link on the way.

    Each folder of ``rel`` is opened relative to the one before with ``O_NOFOLLOW``, and
    the file itself too (non-blocking, so a FIFO cannot hang the caller); it must be a
    regular file. Yields the file descriptor and its ``fstat``; closes it after.

    Raises
    ------
    UnsafeFileError
        A component is a link, the file is not a regular file, or ``rel`` leaves the folder.
    """
    parts = Path(rel).parts
    if not parts or Path(rel).is_absolute() or any(p in ("..", ".", "") for p in parts):
        raise UnsafeFileError(f"{rel!r} is not a path inside the upload")
    fds: list[int] = []
    try:
        fds.append(os.open(upload_dir, _DIR_FLAGS))
        for part in parts[:-1]:
            fds.append(os.open(part, _DIR_FLAGS, dir_fd=fds[-1]))
        fd = os.open(parts[-1], _OPEN_FLAGS, dir_fd=fds[-1])
    except OSError as exc:
        for d in fds:
            os.close(d)
        if exc.errno in (errno.ELOOP, errno.ENOTDIR):  # a link, or a link used as a folder
            raise UnsafeFileError(f"{rel} is a symbolic link or lies behind one") from None
        raise
    for d in fds:
        os.close(d)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UnsafeFileError(f"{rel} is {_kind(st.st_mode)}, not a regular file")
        os.set_blocking(fd, True)
        yield fd, st
    finally:
        os.close(fd)


def read_upload_bytes(upload_dir: Path, rel: str, *, limit: int) -> bytes:
    """The whole of a small upload file, read safely; ``ValueError`` past ``limit`` bytes."""
    with open_upload_file(upload_dir, rel) as (fd, st):
        if st.st_size > limit:
            raise ValueError(
                f"{rel} is {st.st_size / 2**20:.1f} MB, over the {limit / 2**20:.0f} MB "
                "limit for this file; upload a smaller one"
            )
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"{rel} grew past the {limit / 2**20:.0f} MB limit while being read")
    return data


def _sha256_stream(fh: Any, *, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    while block := fh.read(chunk):
        h.update(block)
    return h.hexdigest()


def sha256_upload_file(upload_dir: Path, rel: str) -> str:
    """sha256 of ``upload_dir / rel``, opened as :func:`open_upload_file` opens it."""
    with open_upload_file(upload_dir, rel) as (fd, _), os.fdopen(os.dup(fd), "rb") as fh:
        return _sha256_stream(fh)


def sha256_file(path: Path) -> str:
    """sha256 of a regular file; a link or special file raises :class:`UnsafeFileError`."""
    path = Path(path)
    return sha256_upload_file(path.parent, path.name)


def _ignored(name: str) -> bool:
    return name.startswith(("_", ".")) or TMP_MARK in name


def scan_upload_tree(upload_dir: Path) -> tuple[list[str], list[str]]:
    """Walk an upload without following links.

    Returns the relative POSIX paths of its content files (markers and ``_*`` excluded)
    and, separately, the paths that may not be in an upload (links, FIFOs, devices,
    sockets), each with what it is.
    """
    files: list[str] = []
    unsafe: list[str] = []
    stack = [Path()]
    while stack:
        rel_dir = stack.pop()
        with os.scandir(upload_dir / rel_dir) as it:
            entries = sorted(it, key=lambda e: e.name)
        for e in entries:
            if _ignored(e.name):
                continue
            rel = (rel_dir / e.name).as_posix()
            mode = e.stat(follow_symlinks=False).st_mode
            if stat.S_ISDIR(mode):
                stack.append(rel_dir / e.name)
            elif stat.S_ISREG(mode):
                files.append(rel)
            elif stat.S_ISLNK(mode):
                unsafe.append(f"{rel} is a symbolic link (to {os.readlink(e.path)})")
            else:
                unsafe.append(f"{rel} is {_kind(mode)}")
    return sorted(files), sorted(unsafe)


def list_upload_files(upload_dir: Path) -> list[str]:
    """Relative POSIX paths of the upload's regular content files (markers, ``_*``,
    links and special files excluded)."""
    return scan_upload_tree(upload_dir)[0]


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
    """Read and check ``flight.json``; raise ``ValueError`` saying what is wrong.

    The file is read without following links and may be at most
    :data:`MAX_FLIGHT_JSON_BYTES`; nesting too deep for the parser is refused.
    """
    path = Path(path)
    raw = read_upload_bytes(path.parent, path.name, limit=MAX_FLIGHT_JSON_BYTES)
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path.name} is not valid JSON: {exc}") from None
    except RecursionError:
        raise ValueError(
            f"{path.name} is nested too deeply to read; it should be one flat JSON object"
        ) from None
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

    Never raises for a bad upload, whatever it holds: the reason says what the uploader
    should fix, so one upload can never stop the others from being picked up.
    """
    upload_dir = Path(upload_dir)
    base = {"path": upload_dir, "bridge": upload_dir.parent.name, "date": upload_dir.name}
    try:
        return _inspect(upload_dir, base, hash_files=hash_files)
    except Exception as exc:  # a bad upload must never escape as an exception
        detail = str(exc)[:300] or type(exc).__name__
        return Upload(
            **base,
            state="invalid",
            reason=f"could not be checked ({type(exc).__name__}: {detail}); "
            "fix or remove the offending file and write _READY again",
        )


def _some(items: list[str], sep: str = ", ", n: int = 5) -> str:
    """The first ``n`` items, and how many more there are."""
    more = f" and {len(items) - n} more" if len(items) > n else ""
    return sep.join(items[:n]) + more


def link_refusal(path: Path) -> str:
    """Why a bridge or upload folder that is a symbolic link is refused."""
    return (
        f"{path} is a symbolic link (to {os.readlink(path)}); bridge and upload folders must "
        "be real folders inside the landing zone: copy the files in instead of linking them"
    )


def _refuse(base: dict[str, Any], reason: str, files: list[str] | None = None) -> Upload:
    return Upload(**base, state="invalid", reason=reason, files=tuple(files or ()))


def link_problem(upload_dir: Path) -> str | None:
    """Why an upload folder may not be read (it or its bridge folder is a link)."""
    for p in (upload_dir.parent, upload_dir):
        if p.is_symlink():
            return link_refusal(p)
    return None


def _check_side_files(upload_dir: Path, files: list[str]) -> str | None:
    for name, (module, func) in SIDE_FILE_CHECKS.items():
        if name not in files:
            continue
        try:
            size = os.lstat(upload_dir / name).st_size
            if size > MAX_SIDE_FILE_BYTES:
                return (
                    f"{name} is {size / 2**20:.1f} MB, over the "
                    f"{MAX_SIDE_FILE_BYTES / 2**20:.0f} MB limit for it"
                )
            getattr(importlib.import_module(module), func)(upload_dir / name)
        except ValueError as exc:
            return f"{name} cannot be used: {exc}"
    return None


def _inspect(upload_dir: Path, base: dict[str, Any], *, hash_files: bool) -> Upload:
    try:
        validate_inspection_key(base["bridge"], base["date"])
    except InvalidIdError as exc:
        return _refuse(base, str(exc))
    if problem := link_problem(upload_dir):
        return _refuse(base, problem)
    try:
        ready_mode = os.lstat(upload_dir / READY_FILE).st_mode
    except FileNotFoundError:
        return Upload(**base, state="incomplete", reason=f"no {READY_FILE} file yet")
    if not stat.S_ISREG(ready_mode):
        return _refuse(base, f"{READY_FILE} is {_kind(ready_mode)}; write it as a plain file")
    files, unsafe = scan_upload_tree(upload_dir)
    if unsafe:
        return _refuse(
            base,
            f"not regular files: {_some(unsafe, '; ')}. Nothing outside the upload is read: "
            "replace links with the files themselves and remove pipes, devices and sockets",
            files,
        )
    if not any(is_image_name(f) for f in files):
        return _refuse(
            base, f"no images (expected {', '.join(sorted(IMAGE_SUFFIXES))} files)", files
        )
    flight: dict[str, Any] = {}
    try:
        if FLIGHT_FILE in files:
            flight = read_flight_json(upload_dir / FLIGHT_FILE)
        manifest_text = read_upload_bytes(upload_dir, READY_FILE, limit=MAX_READY_BYTES)
        manifest = _parse_manifest(manifest_text.decode("utf-8", errors="replace"))
    except (ValueError, UnsafeFileError) as exc:
        return _refuse(base, str(exc), files)
    if manifest:
        missing = sorted(set(manifest) - set(files))
        unlisted = sorted(set(files) - set(manifest))
        if missing or unlisted:
            parts = []
            if missing:
                parts.append(f"listed in {READY_FILE} but absent: {', '.join(missing[:5])}")
            if unlisted:
                parts.append(f"present but not in {READY_FILE}: {', '.join(unlisted[:5])}")
            return _refuse(base, "manifest mismatch; " + "; ".join(parts), files)
    if problem := _check_side_files(upload_dir, files):
        return _refuse(base, problem, files)
    hashes: dict[str, str] = {}
    if hash_files or manifest:
        for rel in files:
            hashes[rel] = sha256_upload_file(upload_dir, rel)
        bad = sorted(rel for rel, digest in manifest.items() if hashes.get(rel) != digest)
        if bad:
            return _refuse(
                base,
                f"manifest mismatch; sha256 differs for {_some(bad)} "
                "(partial or corrupted transfer: upload again)",
                files,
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
