"""Read a finished sparse-reconstruction stage folder back (for the later stages)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pycolmap

from bridge_pipeline.core.layout import SparseLayout
from bridge_pipeline.reconstruction.georef import Georeference

__all__ = ["SparseModel", "load_sparse_model", "read_georeference"]


def read_georeference(path: SparseLayout | Path) -> Georeference:
    """Read ``georeference.json`` (a file, or the stage folder holding it)."""
    if isinstance(path, SparseLayout) or Path(path).is_dir():
        path = SparseLayout.of(path).georeference
    path = Path(path)
    return Georeference.from_dict(json.loads(path.read_text(encoding="utf-8")))


@dataclasses.dataclass(frozen=True)
class SparseModel:
    """The georeferenced camera model of one inspection.

    Attributes
    ----------
    reconstruction : pycolmap.Reconstruction
        Cameras, poses (``cam_from_world`` maps ``xyz_local`` to the camera frame) and
        sparse points, all in the local CRS frame (metres) when georeferenced.
    georeference : Georeference
        CRS, origin and residuals; ``georeference.to_crs(xyz_local)`` gives CRS coordinates.
    stage_dir : Path
    """

    reconstruction: pycolmap.Reconstruction
    georeference: Georeference
    stage_dir: Path

    @property
    def layout(self) -> SparseLayout:
        """The stage folder's files."""
        return SparseLayout(self.stage_dir)

    @property
    def georeferenced(self) -> bool:
        return self.georeference.georeferenced

    def camera_centres_local(self) -> dict[str, np.ndarray]:
        """Image name to projection centre ``xyz_local`` (3,), metres."""
        rec = self.reconstruction
        return {
            rec.image(i).name: np.asarray(rec.image(i).projection_center(), dtype=float)
            for i in rec.reg_image_ids()
        }

    def points_local(self) -> tuple[np.ndarray, np.ndarray]:
        """Sparse points: ``xyz_local`` (n, 3) float64 metres and ``rgb`` (n, 3) uint8."""
        pts = self.reconstruction.points3D
        if len(pts) == 0:
            return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
        xyz = np.array([p.xyz for p in pts.values()], dtype=float)
        rgb = np.array([p.color for p in pts.values()], dtype=np.uint8)
        return xyz, rgb


def load_sparse_model(stage_dir: SparseLayout | Path) -> SparseModel:
    """Load ``model/`` and ``georeference.json`` from a sparse-reconstruction stage folder.

    Raises
    ------
    FileNotFoundError
        When the folder holds no finished model.
    """
    lay = SparseLayout.of(stage_dir)
    if not lay.model_images.is_file() or not lay.georeference.is_file():
        raise FileNotFoundError(
            f"no sparse model in {lay.dir} (expected {lay.model_dir.name}/ and "
            f"{lay.georeference.name}); run the {lay.stage} stage first"
        )
    return SparseModel(
        reconstruction=pycolmap.Reconstruction(lay.model_dir),
        georeference=read_georeference(lay.georeference),
        stage_dir=lay.dir,
    )
