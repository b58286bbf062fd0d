"""Asset ``flight_images``: the upload, copied into the store and catalogued."""

from dagster import (
    AssetExecutionContext,
    DataVersion,
    Failure,
    MaterializeResult,
    MetadataValue,
    asset,
)

from bridge_pipeline.core.landing import inspect_upload
from bridge_pipeline.core.layout import ImagesLayout
from bridge_pipeline.images import IngestError, ingest_upload
from bridge_pipeline.images.catalogue import CODE_VERSION as INGEST_CODE_VERSION
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.metadata import image_md
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.resources import LandingZone, StoreResource
from bridge_pipeline.orchestration.staleness import ingest_data_version
from bridge_pipeline.orchestration.versions import code_version


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags("flight_images"),
    code_version=code_version("flight_images"),
    group_name="ingest",
    kinds={"python", "parquet"},
    description="The flight's images in the store, with a catalogue (EXIF, GPS, camera) "
    "and the files left out with the reason.",
)
def flight_images(
    context: AssetExecutionContext, landing: LandingZone, store: StoreResource
) -> MaterializeResult:
    key = inspection_key(context)
    lay = store.layout(key)
    upload = inspect_upload(landing.upload_dir(key))
    if upload.state != "ready":
        raise Failure(
            f"upload {upload.path} is {upload.state}: {upload.reason}", allow_retries=False
        )

    def progress(i: int, n: int, name: str) -> None:
        if i % 25 == 0:
            context.log.info(f"reading image {i + 1}/{n}: {name}")

    try:
        with lay.writing(ImagesLayout) as out:
            result = ingest_upload(upload, out, progress=progress)
    except IngestError as exc:
        raise Failure(str(exc), allow_retries=False) from exc
    done = lay.images
    cat = result.catalogue
    return MaterializeResult(
        data_version=DataVersion(ingest_data_version(upload.content_hash, INGEST_CODE_VERSION)),
        metadata={
            "images": result.n_images,
            "excluded": len(result.excluded),
            "excluded_reasons": MetadataValue.json(
                result.excluded["reason"].value_counts().to_dict()
            ),
            "gps_coverage_pct": round(100 * result.gps_coverage, 1),
            "camera": f"{result.camera[0] or '?'} {result.camera[1] or '?'}",
            "resolution_px": f"{int(cat['width'].median())}x{int(cat['height'].median())}",
            "content_hash": upload.content_hash,
            "folder": MetadataValue.path(str(done.dir)),
            "catalogue": MetadataValue.path(str(done.catalogue)),
            "contact_sheet": image_md(done.contact_sheet, title="contact sheet"),
        },
    )
