"""Files of the damage-cube stage: write them atomically, read them back.

``out_dir`` (normally the inspection's ``damage_cubes`` stage folder; file names are those
of :class:`~bridge_pipeline.core.layout.CubesLayout`) receives the damage cubes as Parquet
and CSV (section 2 of the contract, plus ``polyline_crs_m``), the element condition record
as Parquet and CSV (section 3, plus ``note``) and the summary (JSON, with the file names).
Each file is written under a temporary name and renamed into place; in the CSV files list
columns are JSON text. Parquet files carry an explicit schema, so an empty table keeps its
types. Both tables are read back through their contracts
(:data:`~bridge_pipeline.core.contracts.DAMAGE_CUBES`,
:data:`~bridge_pipeline.core.contracts.ELEMENT_CONDITIONS`).

:func:`photo_files_by_name` gives the stage the photo behind each defect's best image.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from bridge_pipeline.core.atomic import atomic_file, write_text_atomic
from bridge_pipeline.core.contracts import (
    CATALOGUE,
    DAMAGE_CUBES,
    ELEMENT_CONDITIONS,
    TableContract,
)
from bridge_pipeline.core.layout import CubesLayout, ImagesLayout, PhotoId
from bridge_pipeline.cubes.build import CubesResult
from bridge_pipeline.cubes.schema import (
    DAMAGE_CUBE_SCHEMA,
    ELEMENT_CONDITION_SCHEMA,
    arrow_schema,
    conform,
    to_csv_frame,
)
from bridge_pipeline.cubes.tracking import PreviousCubes

__all__ = [
    "photo_files_by_name",
    "read_damage_cubes",
    "read_element_conditions",
    "write_cubes",
]


def _write_table(df: pd.DataFrame, schema, parquet: Path, csv: Path) -> None:
    df = conform(df, schema)
    table = pa.Table.from_pandas(df, schema=arrow_schema(schema), preserve_index=False)
    with atomic_file(parquet) as tmp:
        pq.write_table(table, tmp)
    with atomic_file(csv) as tmp:
        to_csv_frame(df, schema).to_csv(tmp, index=False)


def write_cubes(
    result: CubesResult, out_dir: CubesLayout | str | os.PathLike[str]
) -> dict[str, Path]:
    """Write the stage's five files into ``out_dir`` (created if needed).

    Returns
    -------
    dict of str to Path
        ``cubes_parquet``, ``cubes_csv``, ``conditions_parquet``, ``conditions_csv``,
        ``summary``. The summary is written last, so its presence means the tables are
        complete.
    """
    out = CubesLayout.of(out_dir)
    out.dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "cubes_parquet": out.table,
        "cubes_csv": out.csv,
        "conditions_parquet": out.conditions,
        "conditions_csv": out.conditions_csv,
        "summary": out.summary,
    }
    _write_table(result.cubes, DAMAGE_CUBE_SCHEMA, out.table, out.csv)
    _write_table(result.conditions, ELEMENT_CONDITION_SCHEMA, out.conditions, out.conditions_csv)
    summary = {**result.summary, "files": {k: p.name for k, p in paths.items()}}
    write_text_atomic(out.summary, json.dumps(summary, indent=2, sort_keys=True))
    return paths


def _read(path: Path, contract: TableContract, schema) -> pd.DataFrame:
    """A table of the stage, checked against its contract, in the contract's dtypes."""
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} not found: run the damage-cube stage for that inspection first"
        )
    df = pd.read_parquet(path)
    contract.check(df, path)
    return conform(df, schema)


def read_damage_cubes(folder: CubesLayout | str | os.PathLike[str]) -> PreviousCubes:
    """An inspection's damage cubes, ready to pass as ``previous`` to the next one.

    Parameters
    ----------
    folder : CubesLayout or path
        The folder :func:`write_cubes` wrote (``.../damage_cubes``).

    Returns
    -------
    PreviousCubes
        ``damage_cubes`` in the contract's dtypes (list columns as Python lists) and
        ``uid_high_water`` from the stage's summary (0 when the file is absent).
    """
    lay = CubesLayout.of(folder)
    df = _read(lay.table, DAMAGE_CUBES, DAMAGE_CUBE_SCHEMA)
    high = 0
    if lay.summary.is_file():
        high = int(json.loads(lay.summary.read_text(encoding="utf-8")).get("uid_high_water", 0))
    return PreviousCubes(damage_cubes=df, uid_high_water=high)


def read_element_conditions(folder: CubesLayout | str | os.PathLike[str]) -> pd.DataFrame:
    """An inspection's element condition record, in the contract's dtypes."""
    lay = CubesLayout.of(folder)
    return _read(lay.conditions, ELEMENT_CONDITIONS, ELEMENT_CONDITION_SCHEMA)


def photo_files_by_name(images: ImagesLayout | str | os.PathLike[str]) -> dict[str, str]:
    """Each photo of the inspection's catalogue by its file-safe name (the name the defect
    stage gives its masks and overlays, and the mapped defects' ``best_image``): the
    ``image_suffix`` mapping :func:`~bridge_pipeline.cubes.build_damage_cubes` takes.

    ``images`` is the ``flight_images`` stage (its folder or layout); without a catalogue
    the mapping is empty. Names come from :class:`~bridge_pipeline.core.layout.PhotoId`,
    so photos in sub-folders (``a/DJI_0001.JPG`` -> ``a__DJI_0001``) keep their path.
    """
    lay = ImagesLayout.of(images)
    if not lay.catalogue.is_file():
        return {}
    files = [str(f) for f in CATALOGUE.read(lay.catalogue)["file"]]
    return {PhotoId(f).name: f for f in files}
