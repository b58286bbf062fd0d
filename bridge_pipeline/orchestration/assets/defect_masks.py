"""Asset ``defect_masks``: cracks and spalls found and measured in every photo.

A thin adapter over :func:`bridge_pipeline.defects.stage.process_images`. Its code
version includes the default detector's configuration hash (parameters, code version and
the shipped model's bytes), so a retrained model or changed defaults mark this stage and
what follows stale, nothing upstream.
"""

from dagster import AssetExecutionContext, Config, MaterializeResult, MetadataValue, asset
from pydantic import Field

from bridge_pipeline.core.contracts import CATALOGUE, DEFECTS
from bridge_pipeline.core.layout import DefectsLayout, PhotoId
from bridge_pipeline.defects.config import DETECTORS, DetectorConfig, preset
from bridge_pipeline.defects.stage import process_images
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.metadata import image_md
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version


class DefectMasksConfig(Config):
    detector: str = Field(default="default", description=f"one of {list(DETECTORS)}")
    model_path: str | None = Field(
        default=None, description="crack model file (default: the model shipped in the package)"
    )

    def build(self) -> DetectorConfig:
        cfg = preset(self.detector)
        if self.model_path:
            cfg = DetectorConfig(detector=cfg.detector, model_path=self.model_path)
        return cfg


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags("defect_masks"),
    deps=[flight_images],
    code_version=code_version("defect_masks"),
    group_name="defects",
    kinds={"opencv", "parquet"},
    description="Per photo: a lossless defect mask (PNG), an overlay, and one table row per "
    "connected defect (type, contour, box, area, skeleton length, widths in px).",
)
def defect_masks(
    context: AssetExecutionContext, config: DefectMasksConfig, store: StoreResource
) -> MaterializeResult:
    lay = store.layout(inspection_key(context))
    photos = [PhotoId(f) for f in CATALOGUE.read(lay.images.catalogue)["file"]]
    detector = config.build()

    def progress(done: int, total: int, name: str) -> None:
        if done % 10 == 0 or done == total:
            context.log.info(f"defects: {done}/{total} photos ({name})")

    with lay.writing(DefectsLayout) as out:
        summary = process_images(
            [lay.images.image(p) for p in photos],
            out,
            detector,
            progress,
            names=[p.name for p in photos],
        )
    done = lay.defects
    table = DEFECTS.read(done.table)
    sample = next(iter(sorted(done.overlays_dir.glob("*.jpg"))), None)
    if not table.empty:
        busiest = done.overlay(str(table["image"].value_counts().idxmax()))
        if busiest.is_file():
            sample = busiest
    return MaterializeResult(
        metadata={
            "images": summary.images_processed,
            "images_with_defects": summary.images_with_defects,
            "defects": summary.n_defects,
            "defects_by_type": MetadataValue.json(summary.defects_by_type),
            "detector": f"{summary.detector} ({summary.config_hash[:8]})",
            "model_sha256": summary.model_sha256 or "",
            "seconds": round(summary.seconds, 1),
            "table": MetadataValue.path(str(done.table)),
            **({"overlay": image_md(sample, title=sample.stem)} if sample else {}),
        }
    )
