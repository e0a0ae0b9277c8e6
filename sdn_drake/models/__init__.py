"""Learned models (torch only): encoders, the switching density network, baselines, one
training engine, checkpoints."""

from sdn_drake.models.io import load_model, save_model
from sdn_drake.models.networks import MixtureDensityNetwork, Regressor, SwitchingDensityNetwork
from sdn_drake.models.switching import GumbelSwitch, TemperatureSchedule
from sdn_drake.models.training import (BaselineConfig, SdnConfig, mean_negative_log_likelihood,
                                       train_baseline, train_sdn)

__all__ = ["SwitchingDensityNetwork", "MixtureDensityNetwork", "Regressor", "GumbelSwitch",
           "TemperatureSchedule", "SdnConfig", "BaselineConfig", "train_sdn", "train_baseline",
           "mean_negative_log_likelihood", "save_model", "load_model"]
