"""Where every artefact of an inspection lives: the one place that names stage files.

An inspection's record is one folder, ``<store>/<bridge>/<date>/``, with a folder per
stage named like its asset::

    flight_images/         images/<photo path>, excluded/, catalogue.parquet, ...
    defect_masks/          masks/<photo>.png, overlays/<photo>.jpg, defects.parquet
    sparse_reconstruction/ model/ (COLMAP binary model), georeference.json, ...
    dense_reconstruction/  fused.ply, dense.json (COLMAP workspace: images/ sparse/ stereo/)
    georeferenced_cloud/   cloud.las, cloud.laz, cloud_local.ply, cloud.json, previews
    element_labels/        elements.parquet, labelled.las/.laz, labelled_local.ply, ...
    growth_diffs/          pairs.parquet, regions.parquet, masks/<photo>.png, ...
    mapped_defects/        defects3d.parquet, candidates.parquet, observations.parquet
    damage_cubes/          damage_cubes.parquet, element_conditions.parquet, CSVs
    gis_layers/            <bridge>_<date>.gpkg, <bridge>_<date>_defects.geojson
    ifc_export/            <bridge>_<date>.ifc
    revit_csv/             damage_cubes_revit.csv
    inspection_report/     index.html, viewer.html, thumbnails/

:class:`InspectionLayout` gives a typed accessor for each (``layout.defects.table``,
``layout.defects.mask(photo)``, ``layout.cloud.las``); a stage's layout class can also be
built on any folder (``DefectsLayout(tmp)``), which is how a stage writes into the
store's temporary folder before it is swapped in whole. Nothing outside this module
spells a stage's file names.

A photo has one identity across stages, :class:`PhotoId`: its path in the upload
(``a/DJI_0001.JPG``, the catalogue's ``file`` and the COLMAP image name) and, derived
from it, one file-safe name for the files made per photo (``a__DJI_0001``).

Pure: no dagster import (the orchestration layer builds layouts from its store resource).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from pathlib import Path, PurePosixPath
from typing import ClassVar, TypeVar

from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore

__all__ = [
    "BRIDGE_RECIPE_FILE",
    "IMAGE_SUFFIXES",
    "UPLOAD_FLIGHT_FILE",
    "UPLOAD_GAUGES_FILE",
    "UPLOAD_GCPS_FILE",
    "UPLOAD_READY_FILE",
    "CloudLayout",
    "CubesLayout",
    "DefectsLayout",
    "DenseLayout",
    "ElementsLayout",
    "GisLayout",
    "GrowthLayout",
    "IfcLayout",
    "ImagesLayout",
    "InspectionLayout",
    "MappingLayout",
    "PhotoId",
    "ReportLayout",
    "RevitLayout",
    "SparseLayout",
    "StageLayout",
    "photo_name",
]

# --- the landing zone: what an upload may carry beside its photos (docs/ingest.md) ---
UPLOAD_FLIGHT_FILE = "flight.json"
UPLOAD_GCPS_FILE = "gcps.csv"
UPLOAD_GAUGES_FILE = "crack_gauges.csv"
UPLOAD_READY_FILE = "_READY"
# a bridge's element recipe, beside its inspections in the store (docs/elements.md)
BRIDGE_RECIPE_FILE = "elements.yaml"
# photo files an upload may hold (lower-case suffixes)
IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".tif", ".tiff"})


@dataclasses.dataclass(frozen=True, order=True)
class PhotoId:
    """One photo of an inspection, spelled one way everywhere.

    ``path`` is the photo's path in the upload, POSIX, relative (``a/DJI_0001.JPG``): the
    catalogue's ``file``, the name COLMAP gives the image, and the key of every per-photo
    table row. ``name`` is the file-safe name of the files made for the photo (masks,
    overlays, growth maps): the path without its suffix, sub-folders joined with ``__``
    (``a__DJI_0001``). Two photos of one upload never share a ``name``: the upload is
    refused at ingest when two paths differ only in their suffix (``a.jpg``, ``a.png``).
    """

    path: str

    def __post_init__(self) -> None:
        p = PurePosixPath(str(self.path).replace("\\", "/"))
        if p.is_absolute() or ".." in p.parts or not p.parts:
            raise ValueError(f"a photo's path must be relative to the upload, got {self.path!r}")
        object.__setattr__(self, "path", p.as_posix())

    @property
    def name(self) -> str:
        return PurePosixPath(self.path).with_suffix("").as_posix().replace("/", "__")

    def __str__(self) -> str:
        return self.path

    @classmethod
    def of(cls, photo: PhotoId | str) -> PhotoId:
        return photo if isinstance(photo, PhotoId) else cls(str(photo))


def photo_name(image: PhotoId | str) -> str:
    """The file-safe name of a photo given as a per-photo table's ``image`` value: the
    defect table holds the name already (:attr:`PhotoId.name`); a path in the upload (with
    sub-folders or an image suffix) is converted."""
    if isinstance(image, PhotoId):
        return image.name
    s = str(image)
    if "/" in s or "\\" in s or PurePosixPath(s).suffix.lower() in IMAGE_SUFFIXES:
        return PhotoId(s).name
    return s


S = TypeVar("S", bound="StageLayout")


@dataclasses.dataclass(frozen=True)
class StageLayout:
    """The files of one stage, in the folder ``dir`` (the store's, or a temporary one)."""

    dir: Path
    stage: ClassVar[str] = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "dir", Path(self.dir))

    @classmethod
    def of(cls: type[S], where: S | Path | str) -> S:
        """``where`` as this stage's layout (a folder is wrapped, a layout kept)."""
        if isinstance(where, cls):
            return where
        if isinstance(where, StageLayout):
            raise TypeError(f"expected the {cls.stage} folder, got the {where.stage} one")
        return cls(Path(where))

    @classmethod
    def relative(cls: type[S]) -> S:
        """The stage's layout relative to the inspection folder (``defect_masks/...``): for
        links inside an inspection, and for a file's name in a message."""
        return cls(Path(cls.stage))

    def __fspath__(self) -> str:
        return str(self.dir)

    def partial(self, name: str) -> Path:
        """A temporary file beside ``name`` that readers ignore until it is renamed."""
        return self.dir / f".{name}.partial"


@dataclasses.dataclass(frozen=True)
class ImagesLayout(StageLayout):
    stage: ClassVar[str] = "flight_images"

    @property
    def images_dir(self) -> Path:
        return self.dir / "images"

    def image(self, photo: PhotoId | str) -> Path:
        return self.images_dir / PhotoId.of(photo).path

    @property
    def excluded_dir(self) -> Path:
        return self.dir / "excluded"

    @property
    def catalogue(self) -> Path:
        return self.dir / "catalogue.parquet"

    @property
    def excluded(self) -> Path:
        return self.dir / "excluded.parquet"

    @property
    def contact_sheet(self) -> Path:
        return self.dir / "contact_sheet.jpg"

    @property
    def summary(self) -> Path:
        return self.dir / "upload.json"

    @property
    def flight_json(self) -> Path:
        return self.dir / UPLOAD_FLIGHT_FILE

    @property
    def gcps_csv(self) -> Path:
        return self.dir / UPLOAD_GCPS_FILE

    @property
    def gauges_csv(self) -> Path:
        return self.dir / UPLOAD_GAUGES_FILE


@dataclasses.dataclass(frozen=True)
class DefectsLayout(StageLayout):
    stage: ClassVar[str] = "defect_masks"

    @property
    def table(self) -> Path:
        return self.dir / "defects.parquet"

    @property
    def summary(self) -> Path:
        return self.dir / "summary.json"

    @property
    def masks_dir(self) -> Path:
        return self.dir / "masks"

    @property
    def overlays_dir(self) -> Path:
        return self.dir / "overlays"

    def mask(self, photo: PhotoId | str) -> Path:
        """The photo's defect mask (PNG, 0 background / 255 defect)."""
        return self.masks_dir / f"{_name(photo)}.png"

    def overlay(self, photo: PhotoId | str) -> Path:
        return self.overlays_dir / f"{_name(photo)}.jpg"


@dataclasses.dataclass(frozen=True)
class SparseLayout(StageLayout):
    stage: ClassVar[str] = "sparse_reconstruction"

    @property
    def model_dir(self) -> Path:
        """The COLMAP binary model (cameras.bin, images.bin, points3D.bin, ...)."""
        return self.dir / "model"

    @property
    def model_images(self) -> Path:
        return self.model_dir / "images.bin"

    @property
    def mapper_dir(self) -> Path:
        return self.dir / "_mapper"

    @property
    def database(self) -> Path:
        return self.dir / "database.db"

    @property
    def georeference(self) -> Path:
        return self.dir / "georeference.json"

    @property
    def summary(self) -> Path:
        return self.dir / "summary.json"

    @property
    def cameras_over_gps(self) -> Path:
        return self.dir / "cameras_over_gps.png"

    @property
    def log(self) -> Path:
        return self.dir / "colmap.log"

    @property
    def pairs_without_gps(self) -> Path:
        return self.dir / "pairs_without_gps.txt"


@dataclasses.dataclass(frozen=True)
class DenseLayout(StageLayout):
    """``dense_reconstruction``: the fused cloud, and COLMAP's workspace beside it."""

    stage: ClassVar[str] = "dense_reconstruction"

    @property
    def fused(self) -> Path:
        return self.dir / "fused.ply"

    @property
    def summary(self) -> Path:
        return self.dir / "dense.json"

    @property
    def log(self) -> Path:
        return self.dir / "colmap.log"

    # COLMAP's dense workspace (its own layout, written by image undistortion)
    @property
    def undistorted_images_dir(self) -> Path:
        return self.dir / "images"

    @property
    def undistorted_model_dir(self) -> Path:
        return self.dir / "sparse"

    @property
    def stereo_dir(self) -> Path:
        return self.dir / "stereo"

    @property
    def depth_maps_dir(self) -> Path:
        return self.stereo_dir / "depth_maps"

    @property
    def normal_maps_dir(self) -> Path:
        return self.stereo_dir / "normal_maps"

    def depth_map(self, image_name: str) -> Path:
        """COLMAP's geometric depth map of an undistorted image (its COLMAP name)."""
        return self.depth_maps_dir / f"{image_name}.geometric.bin"

    def normal_map(self, image_name: str) -> Path:
        return self.normal_maps_dir / f"{image_name}.geometric.bin"

    @property
    def patch_match_cfg(self) -> Path:
        return self.stereo_dir / "patch-match.cfg"

    @property
    def fusion_cfg(self) -> Path:
        return self.stereo_dir / "fusion.cfg"

    @property
    def consistency_graphs_dir(self) -> Path:
        return self.stereo_dir / "consistency_graphs"


@dataclasses.dataclass(frozen=True)
class CloudLayout(StageLayout):
    stage: ClassVar[str] = "georeferenced_cloud"

    @property
    def summary(self) -> Path:
        return self.dir / "cloud.json"

    @property
    def local_ply(self) -> Path:
        """The cloud in the model's local metric frame (float32 PLY)."""
        return self.dir / "cloud_local.ply"

    @property
    def las(self) -> Path:
        return self.dir / "cloud.las"

    @property
    def laz(self) -> Path:
        return self.dir / "cloud.laz"

    @property
    def top_png(self) -> Path:
        return self.dir / "top.png"

    @property
    def side_png(self) -> Path:
        return self.dir / "side.png"


@dataclasses.dataclass(frozen=True)
class ElementsLayout(StageLayout):
    stage: ClassVar[str] = "element_labels"

    @property
    def table(self) -> Path:
        return self.dir / "elements.parquet"

    @property
    def csv(self) -> Path:
        return self.dir / "elements.csv"

    @property
    def summary(self) -> Path:
        return self.dir / "elements.json"

    @property
    def las(self) -> Path:
        return self.dir / "labelled.las"

    @property
    def laz(self) -> Path:
        return self.dir / "labelled.laz"

    @property
    def local_ply(self) -> Path:
        return self.dir / "labelled_local.ply"

    @property
    def preview_top(self) -> Path:
        return self.dir / "preview_top.png"

    @property
    def preview_side(self) -> Path:
        return self.dir / "preview_side.png"


@dataclasses.dataclass(frozen=True)
class GrowthLayout(StageLayout):
    stage: ClassVar[str] = "growth_diffs"
    # per-photo image folders, written for every aligned pair
    PER_PHOTO: ClassVar[tuple[str, ...]] = ("masks", "compared", "planes", "overlays")

    @property
    def pairs(self) -> Path:
        return self.dir / "pairs.parquet"

    @property
    def regions(self) -> Path:
        return self.dir / "regions.parquet"

    @property
    def summary(self) -> Path:
        return self.dir / "growth.json"

    @property
    def masks_dir(self) -> Path:
        return self.dir / "masks"

    @property
    def overlays_dir(self) -> Path:
        return self.dir / "overlays"

    def mask(self, photo: PhotoId | str) -> Path:
        """Growth mask of the photo's pair (0 background, 255 grown)."""
        return self.masks_dir / f"{_name(photo)}.png"

    def compared(self, photo: PhotoId | str) -> Path:
        return self.dir / "compared" / f"{_name(photo)}.png"

    def planes(self, photo: PhotoId | str) -> Path:
        return self.dir / "planes" / f"{_name(photo)}.png"

    def overlay(self, photo: PhotoId | str) -> Path:
        return self.overlays_dir / f"{_name(photo)}.jpg"

    def make_dirs(self) -> None:
        for sub in self.PER_PHOTO:
            (self.dir / sub).mkdir(parents=True, exist_ok=True)


@dataclasses.dataclass(frozen=True)
class MappingLayout(StageLayout):
    """``mapped_defects``: the defects in 3-D."""

    stage: ClassVar[str] = "mapped_defects"

    @property
    def table(self) -> Path:
        return self.dir / "defects3d.parquet"

    @property
    def candidates(self) -> Path:
        return self.dir / "candidates.parquet"

    @property
    def observations(self) -> Path:
        return self.dir / "observations.parquet"

    @property
    def summary(self) -> Path:
        return self.dir / "mapping.json"

    @property
    def preview_top(self) -> Path:
        return self.dir / "preview_top.png"


@dataclasses.dataclass(frozen=True)
class CubesLayout(StageLayout):
    stage: ClassVar[str] = "damage_cubes"

    @property
    def table(self) -> Path:
        return self.dir / "damage_cubes.parquet"

    @property
    def csv(self) -> Path:
        return self.dir / "damage_cubes.csv"

    @property
    def conditions(self) -> Path:
        return self.dir / "element_conditions.parquet"

    @property
    def conditions_csv(self) -> Path:
        return self.dir / "element_conditions.csv"

    @property
    def summary(self) -> Path:
        return self.dir / "cubes.json"


@dataclasses.dataclass(frozen=True)
class GisLayout(StageLayout):
    stage: ClassVar[str] = "gis_layers"

    def gpkg(self, key: InspectionKey) -> Path:
        return self.dir / f"{key.bridge}_{key.date}.gpkg"

    def geojson(self, key: InspectionKey) -> Path:
        return self.dir / f"{key.bridge}_{key.date}_defects.geojson"


@dataclasses.dataclass(frozen=True)
class IfcLayout(StageLayout):
    stage: ClassVar[str] = "ifc_export"

    def ifc(self, key: InspectionKey) -> Path:
        return self.dir / f"{key.bridge}_{key.date}.ifc"


@dataclasses.dataclass(frozen=True)
class RevitLayout(StageLayout):
    stage: ClassVar[str] = "revit_csv"

    @property
    def csv(self) -> Path:
        return self.dir / "damage_cubes_revit.csv"


@dataclasses.dataclass(frozen=True)
class ReportLayout(StageLayout):
    stage: ClassVar[str] = "inspection_report"

    @property
    def index(self) -> Path:
        return self.dir / "index.html"

    @property
    def viewer(self) -> Path:
        return self.dir / "viewer.html"

    @property
    def thumbnails_dir(self) -> Path:
        return self.dir / "thumbnails"


def _name(photo: PhotoId | str) -> str:
    """A photo's file-safe name: a :class:`PhotoId`'s, or a string that is one."""
    if isinstance(photo, PhotoId):
        return photo.name
    s = str(photo)
    if not s or "/" in s or "\\" in s or s.startswith("."):
        raise ValueError(f"not a photo's file name: {s!r} (give the PhotoId of its path)")
    return s


STAGE_LAYOUTS: tuple[type[StageLayout], ...] = (
    ImagesLayout,
    DefectsLayout,
    SparseLayout,
    DenseLayout,
    CloudLayout,
    ElementsLayout,
    GrowthLayout,
    MappingLayout,
    CubesLayout,
    GisLayout,
    IfcLayout,
    RevitLayout,
    ReportLayout,
)


@dataclasses.dataclass(frozen=True)
class InspectionLayout:
    """Every artefact of one inspection in a store: ``InspectionLayout(store, key)``."""

    store: LocalArtifactStore
    key: InspectionKey

    @property
    def dir(self) -> Path:
        return self.store.inspection_dir(self.key)

    def stage(self, cls: type[S]) -> S:
        return cls(self.store.stage_dir(self.key, cls.stage))

    def has(self, cls: type[StageLayout]) -> bool:
        """True only when the stage finished writing for this inspection."""
        return self.store.has_stage(self.key, cls.stage)

    @contextlib.contextmanager
    def writing(self, cls: type[S]) -> Iterator[S]:
        """The stage's layout on an empty temporary folder that becomes the stage's
        output, whole, on clean exit (:meth:`LocalArtifactStore.write_stage`)."""
        with self.store.write_stage(self.key, cls.stage) as tmp:
            yield cls(tmp)

    def previous(self, *stages: type[StageLayout]) -> InspectionLayout | None:
        """The bridge's latest inspection before this one whose ``stages`` all finished;
        None for the first inspection of a bridge. The one rule every stage that reads
        the previous inspection uses."""
        prev = self.store.previous_inspection(self.key, tuple(c.stage for c in stages))
        return None if prev is None else InspectionLayout(self.store, prev)

    def deliverables(self) -> list[tuple[str, Path]]:
        """What an inspector opens first, in that order: (label, file) (may not exist)."""
        k = self.key
        return [
            ("inspection summary", self.report.index),
            ("3-D viewer (offline)", self.report.viewer),
            ("damage cubes", self.cubes.csv),
            ("element condition record", self.cubes.conditions_csv),
            ("IFC 4.3 model", self.ifc.ifc(k)),
            ("Revit / Dynamo CSV", self.revit.csv),
            ("GeoPackage", self.gis.gpkg(k)),
            ("point cloud (LAS, CRS)", self.cloud.las),
        ]

    @property
    def recipe(self) -> Path:
        """The bridge's element recipe (``elements.yaml``), shared by its inspections."""
        return self.store.root / self.key.bridge / BRIDGE_RECIPE_FILE

    @property
    def images(self) -> ImagesLayout:
        return self.stage(ImagesLayout)

    @property
    def defects(self) -> DefectsLayout:
        return self.stage(DefectsLayout)

    @property
    def sparse(self) -> SparseLayout:
        return self.stage(SparseLayout)

    @property
    def dense(self) -> DenseLayout:
        return self.stage(DenseLayout)

    @property
    def cloud(self) -> CloudLayout:
        return self.stage(CloudLayout)

    @property
    def elements(self) -> ElementsLayout:
        return self.stage(ElementsLayout)

    @property
    def growth(self) -> GrowthLayout:
        return self.stage(GrowthLayout)

    @property
    def mapping(self) -> MappingLayout:
        return self.stage(MappingLayout)

    @property
    def cubes(self) -> CubesLayout:
        return self.stage(CubesLayout)

    @property
    def gis(self) -> GisLayout:
        return self.stage(GisLayout)

    @property
    def ifc(self) -> IfcLayout:
        return self.stage(IfcLayout)

    @property
    def revit(self) -> RevitLayout:
        return self.stage(RevitLayout)

    @property
    def report(self) -> ReportLayout:
        return self.stage(ReportLayout)
