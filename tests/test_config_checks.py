"""Every config dataclass checks its fields' types and ranges when it is made, from Python as
from YAML, and names the class, the field and the value it refused."""

import math
import re

import numpy as np
import pytest

from sdn_drake.analysis.saturated_certificate import SaturatedCertificateOptions
from sdn_drake.config import ConfigError, config_from_yaml, load_config
from sdn_drake.features import ImageEncoderSpec, StateEncoderSpec
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.experts import MixtureOfExpertsConfig
from sdn_drake.models.selection import ModeSelectionConfig
from sdn_drake.models.switching import TemperatureSchedule
from sdn_drake.models.training import BaselineConfig, SdnConfig
from sdn_drake.systems.kinesthetic import DemonstrationNoise
from sdn_drake.systems.teacher import EnergyTeacherGains
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.identify import IdentifyConfig
from sdn_drake.tasks.inspection import InspectionPipelineConfig
from sdn_drake.tasks.pendulum import PendulumPipelineConfig
from sdn_drake.tasks.suitcase import SuitcasePipelineConfig

NAN = math.nan


@pytest.mark.parametrize("make, field, value, expected", [
    (SdnConfig, "epochs", "10", "a whole number"),
    (SdnConfig, "epochs", 2.5, "a whole number"),
    (SdnConfig, "hard_switch", "yes", "true or false"),
    (SdnConfig, "learning_rate_decay", 1, "true or false"),
    (SdnConfig, "temperature", 0.5, "a TemperatureSchedule"),
    (SdnConfig, "regulariser_weight", NAN, ">= 0"),
    (BaselineConfig, "epochs", True, "a whole number"),
    (ModeSelectionConfig, "tolerance", NAN, ">= 0"),
    (TemperatureSchedule, "start", NAN, "> 0"),
    (PendulumPipelineConfig, "num_seeds", 2.5, "a whole number"),
    (PendulumPipelineConfig, "sdn", None, "a SdnConfig"),
    (PendulumPipelineConfig, "action_noise", NAN, ">= 0 N·m"),
    (InspectionPipelineConfig, "seed", 1.5, "a whole number"),
    (InspectionPipelineConfig, "closed_loop_tours", NAN, "> 0"),
    (SuitcasePipelineConfig, "trials", 1.5, "a whole number"),
    (SuitcasePipelineConfig, "modes", 2.5, "'auto' or a whole number >= 1"),
    (IdentifyConfig, "restarts", 1.5, "a whole number"),
    (ExecutionConfig, "workers", 1.5, "a whole number"),
    (StateEncoderSpec, "hidden", [16.5], "a list (a whole number each)"),
    (ImageEncoderSpec, "image_size", 64.5, "a whole number"),
    (PidLawFamily, "learned", "kp", "a list (text each)"),
    (PidLawFamily, "action_limit", "2", "a number or None"),
    (MixtureOfExpertsConfig, "censored", "yes", "true or false"),
    (EnergyTeacherGains, "balance_angle", -0.1, "> 0 rad"),
    (EnergyTeacherGains, "pump_kd", NAN, "finite"),
    (DemonstrationNoise, "episode_time", "5", "a number"),
    (SaturatedCertificateOptions, "multiplier_degree", 3, "even and >= 0"),
])
def test_a_wrong_value_is_refused_naming_class_field_and_value(make, field, value, expected):
    with pytest.raises(ValueError, match=re.escape(
            f"{make.__name__}.{field} must be {expected}, got {value!r}")):
        make(**{field: value})


def test_tuples_for_list_fields_become_lists():
    spec = ImageEncoderSpec(channels=(8, 8), kernels=(3, 3), strides=(2, 2))
    assert spec.channels == [8, 8] and type(spec.strides) is list
    family = PidLawFamily(num_joints=2, learned=("reference",), wrap_joints=(True, False))
    assert family.learned == ["reference"] and family.wrap_joints == [True, False]


def test_numpy_scalars_are_numbers():
    config = SdnConfig(epochs=np.int64(5), learning_rate=np.float32(0.01))
    assert config.epochs == 5


def test_yaml_runs_the_same_checks_and_names_the_file_and_group():
    with pytest.raises(ConfigError, match=re.escape(
            "c.yaml: sdn: SdnConfig.regulariser_weight must be >= 0, got -1.0")):
        config_from_yaml(PendulumPipelineConfig, "sdn: {regulariser_weight: -1.0}\n", "c.yaml")


def test_a_family_learns_something_and_a_noise_range_is_finite():
    with pytest.raises(ValueError, match=r"PidLawFamily.learned must be a non-empty subset"):
        PidLawFamily(learned=[])
    with pytest.raises(ValueError, match=r"DemonstrationNoise.switch_distance .* finite"):
        DemonstrationNoise(switch_distance=(0.1, math.inf))
    for field in ("learning_rate", "init_noise"):
        with pytest.raises(ValueError, match=f"SdnConfig.{field} must be > 0, got inf"):
            SdnConfig(**{field: math.inf})


def test_a_binary_file_given_as_a_config_is_named(tmp_path):
    path = tmp_path / "model.npz"
    path.write_bytes(b"PK\x03\x04\xfb\x00binary")
    with pytest.raises(ConfigError, match=re.escape(f"{path}: not a text (YAML) file")):
        load_config(SdnConfig, path)
