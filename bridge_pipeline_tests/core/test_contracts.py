"""Every table that crosses stages has one contract, and its writer and readers follow it.

The whole-graph test (orchestration/test_end_to_end.py) reads every table of a real run
through its contract; here the contracts themselves and the writers that stand alone.
"""

from __future__ import annotations

import pandas as pd
import pytest

from bridge_pipeline.core import contracts as C
from bridge_pipeline.cubes.schema import arrow_schema, empty_frame
from bridge_pipeline.defects.stage import DEFECT_SCHEMA, write_defect_table


def test_every_contract_names_its_columns_once():
    for c in C.TABLE_CONTRACTS:
        assert len(set(c.columns)) == len(c.columns), c.name
        assert set(c.required) <= set(c.columns), c.name


def test_typed_writers_use_the_contracts_columns():
    assert tuple(DEFECT_SCHEMA.names) == C.DEFECT_COLUMNS
    assert tuple(arrow_schema(C.DAMAGE_CUBE_SCHEMA).names) == C.DAMAGE_CUBE_COLUMNS
    assert tuple(arrow_schema(C.ELEMENT_CONDITION_SCHEMA).names) == C.ELEMENT_CONDITION_COLUMNS
    assert C.CANDIDATES_COLUMNS[: len(C.DEFECTS3D_COLUMNS)] == C.DEFECTS3D_COLUMNS


def test_the_defect_table_is_written_and_read_through_its_contract(tmp_path):
    row = {
        "image": "a__DJI_0001", "defect_id": 1, "type": "crack", "score": 0.9,
        "area_px": 40, "length_px": 20.0, "max_width_px": 3.0, "mean_width_px": 2.0,
        "orientation_deg": 10.0, "bbox_x_px": 1, "bbox_y_px": 2, "bbox_w_px": 20,
        "bbox_h_px": 3, "centroid_x_px": 10.0, "centroid_y_px": 3.0,
        "contour_xy_px": [[1, 2], [20, 2], [20, 4]],
    }  # fmt: skip
    for rows in ([row], []):
        path = write_defect_table(tmp_path / f"t{len(rows)}.parquet", rows)
        df = C.DEFECTS.read(path)
        assert tuple(df.columns) == C.DEFECT_COLUMNS and len(df) == len(rows)


def test_the_cube_tables_keep_their_contract_when_empty(tmp_path):
    for contract, schema in (
        (C.DAMAGE_CUBES, C.DAMAGE_CUBE_SCHEMA),
        (C.ELEMENT_CONDITIONS, C.ELEMENT_CONDITION_SCHEMA),
    ):
        path = tmp_path / "t.parquet"
        empty_frame(schema).to_parquet(path, index=False)
        assert tuple(contract.read(path).columns) == contract.columns


def test_a_table_that_breaks_its_contract_fails_where_it_is_read(tmp_path):
    path = tmp_path / "elements.parquet"
    pd.DataFrame({"element_id": ["E1"], "name": ["deck"]}).to_parquet(path)
    with pytest.raises(ValueError, match=r"element table of element_labels .* missing column"):
        C.ELEMENTS.read(path)
    with pytest.raises(FileNotFoundError, match="run the stage that writes it first"):
        C.ELEMENTS.read(tmp_path / "absent.parquet")
