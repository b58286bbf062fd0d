"""Resources: where uploads arrive and where artefacts go (from the environment)."""

from __future__ import annotations

from pathlib import Path

from dagster import ConfigurableResource

from bridge_pipeline.core.landing import default_landing_root
from bridge_pipeline.core.layout import InspectionLayout
from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore, default_store_root

__all__ = ["LandingZone", "StoreResource", "default_resources"]


class LandingZone(ConfigurableResource):
    """The landing zone root (``$BRIDGE_PIPELINE_LANDING``, default ``data/landing``)."""

    root: str

    def path(self) -> Path:
        return Path(self.root).absolute()

    def upload_dir(self, key: InspectionKey) -> Path:
        return self.path() / key.bridge / key.date


class StoreResource(ConfigurableResource):
    """The artefact store root (``$BRIDGE_PIPELINE_STORE``, default ``data/store``)."""

    root: str

    def get(self) -> LocalArtifactStore:
        return LocalArtifactStore(Path(self.root))

    def layout(self, key: InspectionKey) -> InspectionLayout:
        """Every artefact of the inspection ``key`` in this store."""
        return InspectionLayout(self.get(), key)


def default_resources() -> dict[str, ConfigurableResource]:
    """Resources from the environment, resolved when the code location loads (so the UI
    shows the real folders)."""
    return {
        "landing": LandingZone(root=str(default_landing_root())),
        "store": StoreResource(root=str(default_store_root())),
    }
