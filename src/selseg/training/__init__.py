from selseg.training.module import SelSegModule
from selseg.training.runner import TrainResult, train

__all__ = ["SelSegModule", "TrainResult", "train"]
