"""Stage 1: flight images. Ingest an upload into the store and catalogue its images."""

from bridge_pipeline.images.catalogue import CatalogueResult, IngestError, build_catalogue
from bridge_pipeline.images.exif import ImageInfo, read_image_info
from bridge_pipeline.images.stage import ingest_upload

__all__ = [
    "CatalogueResult",
    "ImageInfo",
    "IngestError",
    "build_catalogue",
    "ingest_upload",
    "read_image_info",
]
