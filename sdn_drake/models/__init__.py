"""Learned models (torch only): the switching density network, baselines, training, checkpoints."""

from sdn_drake.models.io import load_model, save_model
from sdn_drake.models.networks import (FullyConnectedPolicy, MixtureDensityNetwork,
                                       SwitchingDensityNetwork)
from sdn_drake.models.switching import GumbelSwitch, TemperatureSchedule
from sdn_drake.models.training import (BaselineConfig, SdnConfig, sdn_training_nll, train_fc,
                                       train_mdn, train_sdn)

__all__ = ["SwitchingDensityNetwork", "FullyConnectedPolicy", "MixtureDensityNetwork",
           "GumbelSwitch", "TemperatureSchedule", "SdnConfig", "BaselineConfig", "train_sdn",
           "train_fc", "train_mdn", "sdn_training_nll", "save_model", "load_model"]
