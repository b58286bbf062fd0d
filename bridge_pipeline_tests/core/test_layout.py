"""The artefact layout: one identity per photo, one place that names stage files."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import bridge_pipeline
from bridge_pipeline.core import layout as L
from bridge_pipeline.core.layout import (
    DefectsLayout,
    GrowthLayout,
    InspectionLayout,
    PhotoId,
    StageLayout,
)
from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore

PACKAGE = Path(bridge_pipeline.__file__).parent


def test_a_photo_has_one_spelling_for_its_files():
    a, b = PhotoId("a/DJI_0001.JPG"), PhotoId("b/DJI_0001.JPG")
    assert a.name == "a__DJI_0001" and b.name == "b__DJI_0001"
    assert PhotoId("DJI_0001.JPG").name == "DJI_0001"
    assert PhotoId("a\\b\\x.tif").path == "a/b/x.tif"
    d = DefectsLayout(Path("/s"))
    assert d.mask(a) != d.mask(b)
    assert d.mask(a) == Path("/s/masks/a__DJI_0001.png") == d.mask("a__DJI_0001")
    assert GrowthLayout(Path("/g")).overlay(b) == Path("/g/overlays/b__DJI_0001.jpg")


@pytest.mark.parametrize("bad", ["", "/abs/x.jpg", "../x.jpg", "a/../../x.jpg"])
def test_a_photo_path_must_stay_inside_the_upload(bad):
    with pytest.raises(ValueError, match="relative to the upload"):
        PhotoId(bad)


@pytest.mark.parametrize("bad", ["a/DJI_0001", ".hidden", ""])
def test_a_per_photo_file_is_found_by_photo_or_by_a_file_safe_name_only(bad):
    with pytest.raises(ValueError, match="not a photo's file name"):
        DefectsLayout(Path("/s")).mask(bad)


def test_layouts_wrap_folders_and_refuse_another_stages_layout(tmp_path):
    d = DefectsLayout.of(tmp_path)
    assert DefectsLayout.of(d) is d and d.dir == tmp_path
    with pytest.raises(TypeError, match="expected the defect_masks folder"):
        DefectsLayout.of(GrowthLayout(tmp_path))


def test_every_stage_layout_is_named_like_its_asset():
    from bridge_pipeline.definitions import build_definitions

    assets = {
        k.to_user_string() for k in build_definitions().resolve_asset_graph().get_all_asset_keys()
    }
    stages = {c.stage for c in L.STAGE_LAYOUTS}
    assert stages == assets
    # and each asset is defined in a module of its name (docs/architecture.md, "Names")
    modules = {p.stem for p in (PACKAGE / "orchestration" / "assets").glob("[!_]*.py")}
    assert modules == assets
    assert all(issubclass(c, StageLayout) for c in L.STAGE_LAYOUTS)


def test_inspection_layout_writes_whole_stages_and_finds_the_previous_inspection(tmp_path):
    store = LocalArtifactStore(tmp_path)
    first = InspectionLayout(store, InspectionKey("BR-1", "2025-01-02"))
    later = InspectionLayout(store, InspectionKey("BR-1", "2026-01-02"))
    assert later.previous(DefectsLayout) is None
    with pytest.raises(RuntimeError), first.writing(DefectsLayout) as out:
        out.table.write_text("x")
        raise RuntimeError("killed")
    assert not first.has(DefectsLayout) and not first.defects.table.exists()
    with first.writing(DefectsLayout) as out:
        assert out.dir != first.defects.dir  # a temporary folder, swapped in whole
        out.table.write_text("x")
    assert first.has(DefectsLayout) and first.defects.table.read_text() == "x"
    prev = later.previous(DefectsLayout)
    assert prev is not None and prev.key == first.key
    assert later.previous(DefectsLayout, GrowthLayout) is None  # growth never ran
    assert later.recipe == tmp_path / "BR-1" / "elements.yaml"


# what a stage file name looks like in source: a name with a stage file's suffix, or a
# per-photo folder of a stage
_ARTEFACT = re.compile(r"[\w-]\.(parquet|las|laz|ply|ifc|gpkg|geojson|db|bin|cfg|html)\b")
_SMALL_FILE = re.compile(r"[\w.-]+\.(json|csv|png|jpg|txt|log)")
_PER_PHOTO = {"masks", "overlays", "thumbnails", "compared", "planes", "stereo"}


# files that are not stage artefacts: the synthetic generator's own upload and truth, the
# detector's shipped model and training sets, the bundled web assets, and the detect
# command's own output folder (a mask per photo, named by its stem)
_OUTSIDE_THE_STORE = (
    "core/layout.py",
    "synthetic/",
    "defects/model.py",
    "defects/synthetic.py",
    "defects/train.py",
    "defects/cli.py",
    "report/_viewer_assets.py",
)


def _stage_file_names(path: Path):
    """(line, text) of each string in ``path`` that names a stage file: a name with a stage
    artefact's suffix, a small file's name, or a per-photo folder joined into a path.
    Documentation (docstrings, and strings standing alone as statements) is left out."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    docs = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Expr)}
    joined = {
        id(side)
        for n in ast.walk(tree)
        if isinstance(n, ast.BinOp) and isinstance(n.op, ast.Div)
        for side in (n.left, n.right)
    }
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Constant) and isinstance(node.value, str)):
            continue
        text = node.value
        if id(node) in docs:
            continue
        if (
            _ARTEFACT.search(text)
            or _SMALL_FILE.fullmatch(text.strip())
            or (id(node) in joined and text.strip("/") in _PER_PHOTO)
        ):
            yield node.lineno, text


def test_no_stage_file_name_is_spelled_outside_the_layout():
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if any(rel.startswith(p) for p in _OUTSIDE_THE_STORE):
            continue
        found += [f"{rel}:{line}: {text!r}" for line, text in _stage_file_names(path)]
    assert found == []
