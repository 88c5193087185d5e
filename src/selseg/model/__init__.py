from selseg.model.checkpoint import CheckpointError, CheckpointMeta, load_checkpoint
from selseg.model.encoder import DilatedEncoder, DilatedResNetEncoder, PretrainedWeightsUnavailable
from selseg.model.heads import OoDDecoder, ProjectionHead, SegmentationDecoder
from selseg.model.preprocessing import InputNormalization
from selseg.model.segmenter import PARTS, SelectiveSegmenter, build_model

__all__ = ["CheckpointError", "CheckpointMeta", "DilatedEncoder", "DilatedResNetEncoder", "InputNormalization", "OoDDecoder",
           "PARTS", "PretrainedWeightsUnavailable", "ProjectionHead", "SegmentationDecoder", "SelectiveSegmenter",
           "build_model", "load_checkpoint"]
