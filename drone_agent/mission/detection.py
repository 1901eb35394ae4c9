"""Which person detector the search uses, and how: one choice shared by the agent, the demo and the
mission benchmark, so what the benchmark measures is what flies."""

from __future__ import annotations

from dataclasses import dataclass

from drone_agent.vision.detectors.base import Detector
from drone_agent.vision.pipeline import PipelineConfig

# Best first: an aerial fine-tuned model when one is registered, else the stock SSDLite.
PREFERRED = ("ssdlite-aerial", "ssdlite")
FALLBACK = "ssdlite"


@dataclass(frozen=True, slots=True)
class DetectorChoice:
    """A registered detector by ``name``, its score ``threshold`` (0..1), and tiled inference over
    ``tile_px`` squares overlapping by a third (0: the whole frame only). Small people at 20 m are a
    few tens of pixels tall: tiles magnify them to the size the stock model was trained on."""

    name: str
    threshold: float = 0.3
    tile_px: int = 160

    @property
    def tiles(self) -> tuple[int, int] | None:
        return (self.tile_px, self.tile_px // 3) if self.tile_px else None

    def create(self) -> Detector:
        """The detector in this process (benchmarks, tests)."""
        from drone_agent.vision.detectors import create
        from drone_agent.vision.tiling import TiledDetector

        det = create(self.name, threshold=self.threshold)
        if self.tiles is not None:
            det = TiledDetector(det, tile=self.tiles[0], overlap=self.tiles[1])
        return det

    def pipeline_config(self, jpeg_quality: int = 80) -> PipelineConfig:
        """The same detector in the vision process. Frames stay unannotated: boxes travel beside
        them (the browser draws them) and snapshot crops are clean."""
        return PipelineConfig(
            detector=self.name,
            detector_config={"threshold": self.threshold},
            tiles=self.tiles,
            jpeg_quality=jpeg_quality,
            annotate=False,
        )


def best_detector() -> str:
    """The name of the best registered person detector."""
    from drone_agent.vision.detectors import REGISTRY

    for name in PREFERRED:
        if name in REGISTRY:
            return name
    return next(iter(REGISTRY))


def default_detector(name: str | None = None, threshold: float = 0.3, tile_px: int = 160) -> DetectorChoice:
    """``name``, or the best registered detector when None."""
    return DetectorChoice(name or best_detector(), threshold, tile_px)


def create_detector(choice: DetectorChoice, explicit: bool) -> tuple[Detector, DetectorChoice]:
    """The detector in this process; a default that cannot load (a registered model not yet
    installed) falls back to :data:`FALLBACK`, with a warning. An explicit choice never does."""
    import logging

    from drone_agent.errors import StartupError

    try:
        return choice.create(), choice
    except StartupError as e:
        if explicit or choice.name == FALLBACK:
            raise
        logging.getLogger(__name__).warning(
            "detector %s unavailable (%s); using %s", choice.name, e, FALLBACK
        )
        fallback = DetectorChoice(FALLBACK, choice.threshold, choice.tile_px)
        return fallback.create(), fallback
