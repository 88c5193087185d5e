from selseg.model.encoder import DilatedResNetEncoder, PretrainedWeightsUnavailable
from selseg.model.heads import OoDDecoder, ProjectionHead, SegmentationDecoder
from selseg.model.segmenter import PARTS, SelectiveSegmenter, build_model

__all__ = ["DilatedResNetEncoder", "PretrainedWeightsUnavailable", "OoDDecoder", "ProjectionHead",
           "SegmentationDecoder", "SelectiveSegmenter", "build_model", "PARTS"]
