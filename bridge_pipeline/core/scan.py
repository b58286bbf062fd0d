"""Finding new and changed uploads in the landing zone at a cost that does not grow
with the number of inspections already there.

Two passes share one small JSON-able state (the sensor's cursor):

- **Fast pass** (every tick): one ``stat`` per bridge folder; only bridges whose
  folder changed since the watermark are listed (a new date folder touches its bridge
  folder), and only their changed upload folders become candidates. Uploads that were
  incomplete last time are re-checked (their ``_READY`` lands later, inside a bridge
  folder that may not change again).
- **Sweep** (every tick, bounded): walks all uploads in name order, a fixed number of
  folders per tick, and picks up what the fast pass cannot see, such as an upload
  replaced in place inside an existing date folder. A change is found within one
  sweep round; the number of ticks per round grows with the landing zone, the cost of
  a tick does not.

A candidate whose signature (folder and ``_READY`` modification times and size) is
unchanged since it was last inspected is not hashed again.
"""

from __future__ import annotations

import dataclasses
import os
import stat
import time
from pathlib import Path
from typing import Any

from bridge_pipeline.core.atomic import TMP_MARK
from bridge_pipeline.core.landing import READY_FILE, Upload, inspect_upload, link_refusal

__all__ = ["PollResult", "ScanState", "defer", "plan_scan", "poll_landing", "upload_signature"]

# Modification times can trail the clock (network file systems, coarse timestamps):
# look back this far so nothing written during a tick is missed.
MARGIN_S = 5.0


def _ignored(name: str) -> bool:
    return name.startswith(("_", ".")) or TMP_MARK in name


def _listed(entry: os.DirEntry) -> bool:
    """Folders, and links (which are never followed: they are refused with a reason)."""
    return not _ignored(entry.name) and (entry.is_dir(follow_symlinks=False) or entry.is_symlink())


def upload_signature(upload_dir: Path) -> str | None:
    """A cheap fingerprint of an upload folder; ``None`` when it does not exist."""
    try:
        d = os.lstat(upload_dir)
    except FileNotFoundError:
        return None
    if not stat.S_ISDIR(d.st_mode):  # a link (refused, never followed) or a file
        return f"link:{d.st_mtime_ns}:{d.st_ino}"
    try:
        r = os.lstat(upload_dir / READY_FILE)
        ready = f"{r.st_mtime_ns}:{r.st_size}"
    except FileNotFoundError:
        ready = "-"
    return f"{d.st_mtime_ns}:{ready}"


def _mtime(path: str) -> float:
    try:
        return os.lstat(path).st_mtime
    except FileNotFoundError:
        return 0.0


@dataclasses.dataclass
class ScanState:
    """The cursor. Its size is bounded by in-flight uploads, not by the registry."""

    watermark: float = 0.0
    round_start: float = 0.0
    prev_round_start: float = 0.0
    sweep_pos: str = ""  # "bridge/date" last visited by the sweep
    pending: list[str] = dataclasses.field(default_factory=list)  # incomplete uploads
    # rel path -> signature at last inspection (bounded, most recent last)
    seen: dict[str, str] = dataclasses.field(default_factory=dict)
    max_seen: int = 2000

    @classmethod
    def from_json(cls, data: dict[str, Any] | None) -> ScanState:
        if not data:
            return cls()
        fields = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in fields})

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def remember(self, rel: str, signature: str | None) -> None:
        self.seen.pop(rel, None)
        if signature is not None:
            self.seen[rel] = signature
        while len(self.seen) > self.max_seen:
            self.seen.pop(next(iter(self.seen)))


def _fast_pass(root: Path, since: float) -> list[str]:
    out: list[str] = []
    with os.scandir(root) as it:
        bridges = [e for e in it if _listed(e)]
    for b in bridges:
        if b.stat(follow_symlinks=False).st_mtime <= since:
            continue
        if b.is_symlink():
            out.append(b.name)  # refused, never followed
            continue
        with os.scandir(b.path) as it:
            for d in it:
                if not _listed(d):
                    continue
                if (
                    max(
                        d.stat(follow_symlinks=False).st_mtime,
                        _mtime(os.path.join(d.path, READY_FILE)),
                    )
                    > since
                ):
                    out.append(f"{b.name}/{d.name}")
    return out


def _sweep(root: Path, state: ScanState, budget: int, now: float) -> list[str]:
    """Visit up to ``budget`` upload folders after ``state.sweep_pos``; return candidates."""
    out: list[str] = []
    visited = 0
    start_bridge, _, start_date = state.sweep_pos.partition("/")
    with os.scandir(root) as it:
        bridges = sorted(e.name for e in it if _listed(e))
    for bridge in bridges:
        if bridge < start_bridge:
            continue
        if os.path.islink(root / bridge):
            dates = [""]  # the link itself is the candidate: refused, never followed
        else:
            try:
                with os.scandir(root / bridge) as it:
                    dates = sorted(e.name for e in it if _listed(e))
            except (FileNotFoundError, NotADirectoryError):
                continue
        for date in dates:
            if bridge == start_bridge and date <= start_date:
                continue
            rel = f"{bridge}/{date}" if date else bridge
            path = root / rel
            changed = max(_mtime(str(path)), _mtime(str(path / READY_FILE)))
            if changed > state.prev_round_start - MARGIN_S:
                out.append(rel)
            state.sweep_pos = rel
            visited += 1
            if visited >= budget:
                return out
    # wrapped around: a round is complete
    state.sweep_pos = ""
    state.prev_round_start = state.round_start
    state.round_start = now
    return out


def plan_scan(
    landing_root: Path,
    state: ScanState,
    *,
    sweep_budget: int = 2000,
    max_pending: int = 500,
    now: float | None = None,
) -> list[str]:
    """Return the upload folders (``bridge/date``, relative) worth inspecting this tick.

    Updates ``state`` in place (watermark, sweep position, pending list). Candidates
    whose signature is unchanged since their last inspection are left out.
    """
    now = time.time() if now is None else now
    landing_root = Path(landing_root)
    if not landing_root.is_dir():
        return []
    candidates = dict.fromkeys(state.pending)
    if state.round_start == 0.0:
        # First tick: what is already there is found by the sweep, a bounded slice per
        # tick (a landing zone with years of uploads must not stall the first tick).
        state.round_start = now
    else:
        candidates.update(dict.fromkeys(_fast_pass(landing_root, state.watermark - MARGIN_S)))
    if len(state.pending) < max_pending:
        candidates.update(dict.fromkeys(_sweep(landing_root, state, sweep_budget, now)))
    state.watermark = now
    out = []
    for rel in candidates:
        sig = upload_signature(landing_root / rel)
        if sig is None:
            state.seen.pop(rel, None)
            continue
        if state.seen.get(rel) != sig:
            out.append(rel)
    state.pending = [rel for rel in state.pending if rel in out or rel in state.seen]
    return out


def defer(state: ScanState, rels: list[str]) -> None:
    """Candidates not inspected this tick: look at them first next tick."""
    for rel in rels:
        if rel not in state.pending:
            state.pending.append(rel)


def _inspect_candidate(landing_root: Path, rel: str) -> Upload:
    """:func:`inspect_upload`, or a refusal for a bridge folder that is a link."""
    path = landing_root / rel
    if "/" not in rel:  # a linked bridge folder: its dates are never listed
        return Upload(path=path, bridge=rel, date="*", state="invalid", reason=link_refusal(path))
    return inspect_upload(path)


@dataclasses.dataclass(frozen=True)
class PollResult:
    ready: list[Upload]
    invalid: list[Upload]
    incomplete: list[Upload]
    deferred: int


def poll_landing(
    landing_root: Path,
    state: ScanState,
    *,
    max_inspect: int = 20,
    sweep_budget: int = 2000,
    now: float | None = None,
) -> PollResult:
    """One sensor tick: find candidates, inspect (and hash) at most ``max_inspect``.

    ``state`` is updated in place; serialise it with :meth:`ScanState.to_json`.
    """
    landing_root = Path(landing_root)
    candidates = plan_scan(landing_root, state, sweep_budget=sweep_budget, now=now)
    todo, later = candidates[:max_inspect], candidates[max_inspect:]
    ready: list[Upload] = []
    invalid: list[Upload] = []
    incomplete: list[Upload] = []
    for rel in todo:
        path = landing_root / rel
        sig = upload_signature(path)
        upload = _inspect_candidate(landing_root, rel)
        {"ready": ready, "invalid": invalid, "incomplete": incomplete}[upload.state].append(upload)
        state.remember(rel, sig)
        if upload.state == "incomplete":
            defer(state, [rel])
        elif rel in state.pending:
            state.pending.remove(rel)
    defer(state, later)
    return PollResult(ready=ready, invalid=invalid, incomplete=incomplete, deferred=len(later))
