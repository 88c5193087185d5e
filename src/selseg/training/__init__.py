from selseg.training.module import SelSegModule
from selseg.training.runner import TrainResult, load_model_weights, model_from_config, train

__all__ = ["SelSegModule", "TrainResult", "load_model_weights", "model_from_config", "train"]
