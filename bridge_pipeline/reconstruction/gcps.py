"""Ground control points: read ``gcps.csv`` and triangulate the points from the model.

``gcps.csv`` has one row per *observation* of a GCP in an image::

    name,lat,lon,alt,image,x_px,y_px
    GCP1,46.877201,-96.789812,281.32,DJI_0012.JPG,2311.5,1204.0
    GCP1,46.877201,-96.789812,281.32,DJI_0013.JPG,1876.0,1190.5

- ``name``: the GCP's label; ``lat``/``lon``: WGS 84 degrees; ``alt``: height in metres
  in the *same* vertical reference as the drone's GPS altitude (a datum mismatch shows
  up as a vertical GPS residual).
- ``image``: the photo's path in the upload (``DJI_0012.JPG``, ``a/DJI_0012.JPG`` for a
  photo in a sub-folder; ``\\`` is read as ``/``), as the catalogue's ``file`` column
  (:class:`~bridge_pipeline.core.layout.PhotoId`); ``x_px``/``y_px``: the
  point's pixel position in the full-resolution image, origin at the top-left corner of
  the image (COLMAP's convention: the top-left pixel's centre is ``(0.5, 0.5)``).

A GCP is triangulated robustly (LO-RANSAC on reprojection error,
``pycolmap.estimate_triangulation``) from its observations in registered images; it
needs two such observations with enough parallax.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap

from bridge_pipeline.core.layout import PhotoId

__all__ = ["GCP_COLUMNS", "TriangulatedGCP", "read_gcps_csv", "triangulate_gcps"]

GCP_COLUMNS = ("name", "lat", "lon", "alt", "image", "x_px", "y_px")
_ALIASES = {
    "latitude": "lat",
    "longitude": "lon",
    "altitude": "alt",
    "alt_m": "alt",
    "x": "x_px",
    "y": "y_px",
    "u": "x_px",
    "v": "y_px",
}


def read_gcps_csv(path: Path) -> pd.DataFrame:
    """Read and check ``gcps.csv`` (see the module docstring).

    Returns
    -------
    DataFrame
        Columns ``name, lat, lon, alt, image, x_px, y_px``; one row per observation.

    Raises
    ------
    ValueError
        Missing columns, non-numeric values, or a GCP whose rows disagree on its position;
        the message names the file, row or GCP.
    """
    path = Path(path)
    try:
        df = pd.read_csv(path, skipinitialspace=True, dtype={"name": str, "image": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path.name} is not a readable CSV file: {exc}") from None
    df = df.rename(columns={c: _ALIASES.get(c.strip().lower(), c.strip().lower()) for c in df})
    missing = [c for c in GCP_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(
            f"{path.name} lacks column(s) {missing}; expected a header "
            f"{','.join(GCP_COLUMNS)} with one row per GCP observation in an image"
        )
    df = df[list(GCP_COLUMNS)].copy()
    df["name"] = df["name"].astype(str).str.strip()
    df["image"] = df["image"].astype(str).str.strip().map(_photo_path)
    for c in ("lat", "lon", "alt", "x_px", "y_px"):
        values = pd.to_numeric(df[c], errors="coerce")
        bad = values.isna() | ~np.isfinite(values.to_numpy(dtype=float, na_value=np.nan))
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0]) + 2  # 1-based, after the header
            raise ValueError(
                f"{path.name} line {row}: {c} = {df[c].iloc[row - 2]!r} is not a number"
            )
        df[c] = values.astype(float)
    if ((df["lat"].abs() > 90) | (df["lon"].abs() > 180)).any():
        raise ValueError(f"{path.name}: lat/lon must be WGS 84 degrees (|lat| <= 90, |lon| <= 180)")
    spread = df.groupby("name")[["lat", "lon", "alt"]].agg(lambda s: s.max() - s.min())
    bad_names = spread[(spread[["lat", "lon"]] > 1e-7).any(axis=1) | (spread["alt"] > 1e-3)]
    if len(bad_names):
        raise ValueError(
            f"{path.name}: GCP(s) {list(bad_names.index)} have different positions on different "
            "rows; each GCP must have one lat/lon/alt"
        )
    return df.reset_index(drop=True)


def _photo_path(image: str) -> str:
    """The photo's path in the upload as COLMAP names the image (:class:`PhotoId`); as
    written when it is none (it then matches no registered image)."""
    try:
        return PhotoId(image).path
    except ValueError:
        return image


@dataclasses.dataclass(frozen=True)
class TriangulatedGCP:
    """A GCP and what the model says about it.

    Attributes
    ----------
    name : str
    lat_deg, lon_deg, alt_m : float
        Surveyed position (WGS 84, height as given).
    xyz_sfm : ndarray, shape (3,) or None
        Triangulated position in the model frame of the triangulation; ``None`` when it
        could not be triangulated (see ``note``).
    images_used : tuple of str
        Observations that agreed (RANSAC inliers).
    images_dropped : tuple of str
        Observations left out: image not registered, or reprojection error too large.
    reprojection_error_px : float
        Mean reprojection error of the inlier observations, pixels (NaN if untriangulated).
    note : str
    """

    name: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    xyz_sfm: np.ndarray | None
    images_used: tuple[str, ...] = ()
    images_dropped: tuple[str, ...] = ()
    reprojection_error_px: float = float("nan")
    note: str = ""


def triangulate_gcps(
    rec: pycolmap.Reconstruction,
    gcps: pd.DataFrame,
    *,
    max_reprojection_error_px: float = 8.0,
    min_tri_angle_deg: float = 1.0,
) -> list[TriangulatedGCP]:
    """Triangulate each GCP from its observations in the registered images of ``rec``.

    Parameters
    ----------
    rec : pycolmap.Reconstruction
        The model; the result is in its frame.
    gcps : DataFrame
        As returned by :func:`read_gcps_csv`.
    max_reprojection_error_px : float
        RANSAC threshold; observations farther than this from the robust point are dropped.
    min_tri_angle_deg : float
        Minimum triangulation angle between two rays, degrees.

    Returns
    -------
    list of TriangulatedGCP
        One per GCP name, in order of first appearance.
    """
    by_name = {rec.image(i).name: rec.image(i) for i in rec.reg_image_ids()}
    opts = pycolmap.EstimateTriangulationOptions()
    opts.residual_type = pycolmap.TriangulationResidualType.REPROJECTION_ERROR
    opts.ransac.max_error = float(max_reprojection_error_px)
    opts.min_tri_angle = float(np.deg2rad(min_tri_angle_deg))
    out: list[TriangulatedGCP] = []
    for name, rows in gcps.groupby("name", sort=False):
        first = rows.iloc[0]
        base = {
            "name": str(name),
            "lat_deg": float(first["lat"]),
            "lon_deg": float(first["lon"]),
            "alt_m": float(first["alt"]),
        }
        usable = rows[rows["image"].isin(by_name.keys())]
        not_registered = tuple(rows.loc[~rows["image"].isin(by_name.keys()), "image"])
        if len(usable) < 2:
            out.append(
                TriangulatedGCP(
                    **base,
                    xyz_sfm=None,
                    images_dropped=not_registered,
                    note=f"observed in {len(usable)} registered image(s); 2 are needed",
                )
            )
            continue
        images = [by_name[i] for i in usable["image"]]
        uv = usable[["x_px", "y_px"]].to_numpy(dtype=float)
        est = pycolmap.estimate_triangulation(
            uv, [im.cam_from_world() for im in images], [im.camera for im in images], opts
        )
        if est is None:
            out.append(
                TriangulatedGCP(
                    **base,
                    xyz_sfm=None,
                    images_dropped=not_registered + tuple(usable["image"]),
                    note="the observations do not agree on one point (mis-click or wrong image?)"
                    " or the rays are too parallel",
                )
            )
            continue
        xyz = np.asarray(est["xyz"], dtype=float).reshape(3)
        inl = np.asarray(est["inliers"], dtype=bool)
        errs = [
            float(np.linalg.norm(np.asarray(im.project_point(xyz)) - uv[k]))
            for k, im in enumerate(images)
            if inl[k] and im.project_point(xyz) is not None
        ]
        used = tuple(usable["image"].to_numpy()[inl])
        dropped = not_registered + tuple(usable["image"].to_numpy()[~inl])
        out.append(
            TriangulatedGCP(
                **base,
                xyz_sfm=xyz,
                images_used=used,
                images_dropped=dropped,
                reprojection_error_px=float(np.mean(errs)) if errs else float("nan"),
                note="" if not dropped else f"{len(dropped)} observation(s) left out",
            )
        )
    return out
