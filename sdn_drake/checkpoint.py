"""Checkpoints: named numpy arrays plus a JSON config in one ``.npz`` file, one schema for every
model (SDN, MDN, regressor; state or image encoder).

This is the only thing the Drake side needs from training. It is read with
``allow_pickle=False`` (no code from the file ever runs) and needs no torch. Writing is atomic.

Contents: ``format``; ``config``, JSON of a :class:`ModelDescription` (model, encoder spec, law
family, number of modes or components, target) plus ``training`` (seed, config, seconds) and
``package_version``; and one array per model weight, named as in the torch ``state_dict``
(``array/encoder.net.0.weight``, ...). Reading checks, before anything sized from the config is
allocated, that every array is a finite real floating array of the shape the config implies.
"""

import json
from dataclasses import dataclass

import numpy as np

from sdn_drake.config import ConfigError, config_from_dict, config_to_dict
from sdn_drake.features import ENCODER_SPECS, EncoderSpec, feature_dim
from sdn_drake.files import atomic_write, read_npz
from sdn_drake.families import LawFamily, family_from_dict

FORMAT = "sdn-drake-checkpoint-v2"
MODEL_KINDS = ("sdn", "mdn", "regressor")
TARGETS = ("action", "law")
MAX_CHECKPOINT_BYTES = 256 * 2 ** 20


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or does not fit what it is used for."""


@dataclass
class ModelDescription:
    """What a checkpoint holds: enough to rebuild the model (torch) or evaluate it (numpy).

    Attributes:
        model: "sdn", "mdn" or "regressor".
        encoder: a StateEncoderSpec or ImageEncoderSpec.
        family: the law family (PID, or linear in its weights over features).
        num_modes: K of an SDN, or the components of an MDN (1 for a regressor).
        target: "law" (SDN; law-level baselines) or "action" (action-level baselines).
    """

    model: str
    encoder: EncoderSpec
    family: LawFamily
    num_modes: int = 1
    target: str = "law"

    @property
    def observation(self) -> str:
        return self.encoder.type

    def to_dict(self) -> dict:
        return {"model": self.model, "encoder": {"type": self.encoder.type,
                                                 **config_to_dict(self.encoder)},
                "family": config_to_dict(self.family), "num_modes": self.num_modes,
                "target": self.target}

    @classmethod
    def from_dict(cls, config, source: str) -> "ModelDescription":
        """Parses and checks a checkpoint's config; CheckpointError naming the field."""
        if not isinstance(config, dict):
            raise CheckpointError(f"{source}: config must be a mapping, got "
                                  f"{type(config).__name__}")
        for name in ("model", "encoder", "family", "num_modes", "target"):
            if name not in config:
                raise CheckpointError(f"{source}: config has no field {name!r}")
        model, target, num_modes = config["model"], config["target"], config["num_modes"]
        if model not in MODEL_KINDS:
            raise CheckpointError(f"{source}: config.model is {model!r}; expected one of "
                                  f"{MODEL_KINDS}")
        if target not in TARGETS or (model == "sdn" and target != "law"):
            raise CheckpointError(f"{source}: config.target is {target!r}; expected one of "
                                  f"{TARGETS} ('law' for an sdn)")
        if isinstance(num_modes, bool) or not isinstance(num_modes, int) or num_modes < 1 \
                or (model == "regressor" and num_modes != 1):
            raise CheckpointError(f"{source}: config.num_modes must be a positive integer "
                                  f"(1 for a regressor), got {num_modes!r}")
        encoder = config["encoder"]
        if not isinstance(encoder, dict) or encoder.get("type") not in ENCODER_SPECS:
            raise CheckpointError(f"{source}: config.encoder must be a mapping with type "
                                  f"{tuple(ENCODER_SPECS)}, got {encoder!r}")
        try:
            spec = config_from_dict(ENCODER_SPECS[encoder["type"]],
                                    {k: v for k, v in encoder.items() if k != "type"},
                                    f"{source}: config.encoder")
            family = family_from_dict(config["family"], f"{source}: config.family")
        except ConfigError as err:
            raise CheckpointError(str(err)) from err
        return cls(model, spec, family, num_modes, target)

    def output_dim(self) -> int:
        """The encoder's output width."""
        n, p, k = self.family.num_actions, self.family.num_learned, self.num_modes
        if self.model == "sdn":
            return k
        per_component = 2 * n if self.target == "action" else p
        if self.model == "mdn":
            return k * (1 + per_component)
        return n if self.target == "action" else p

    def array_shapes(self) -> dict[str, tuple[int, ...]]:
        """Every array the checkpoint must hold, with its shape (the torch ``state_dict``)."""
        shapes = {}
        out = self.output_dim()
        if self.observation == "state":
            n, periodic = self.family.num_joints, self.family.wrap_mask
            shapes["encoder.feature_mean"] = shapes["encoder.feature_std"] = (
                feature_dim(n, periodic),)
            widths = [self.encoder.input_dim(n, periodic), *self.encoder.hidden, out]
            for i, (w_in, w_out) in enumerate(zip(widths[:-1], widths[1:])):
                shapes[f"encoder.net.{2 * i}.weight"] = (w_out, w_in)
                shapes[f"encoder.net.{2 * i}.bias"] = (w_out,)
        else:
            spec, c = self.encoder, 3
            for i, (channels, kernel) in enumerate(zip(spec.channels, spec.kernels)):
                shapes[f"encoder.net.{2 * i}.weight"] = (channels, c, kernel, kernel)
                shapes[f"encoder.net.{2 * i}.bias"] = (channels,)
                c = channels
            dense = 2 * len(spec.channels) + 1
            flat = c * spec.conv_output_size() ** 2
            shapes[f"encoder.net.{dense}.weight"] = (spec.dense, flat)
            shapes[f"encoder.net.{dense}.bias"] = (spec.dense,)
            shapes[f"encoder.net.{dense + 2}.weight"] = (out, spec.dense)
            shapes[f"encoder.net.{dense + 2}.bias"] = (out,)
        if self.model == "sdn":
            shapes["mode_parameters.weight"] = (self.family.num_learned, self.num_modes)
        elif self.target == "law":
            shapes["output_offset"] = (self.family.num_learned,)
        return shapes


def write_checkpoint(path, description: ModelDescription, arrays: dict[str, np.ndarray],
                     training: dict | None = None, package_version: str = "unknown"):
    """Writes the model ``arrays`` with their description to ``path`` atomically."""
    config = {**description.to_dict(), "training": training or {},
              "package_version": package_version}

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, format=np.array(FORMAT), config=np.array(json.dumps(config)),
                     **{f"array/{k}": np.asarray(v) for k, v in arrays.items()})
    atomic_write(path, write)


def read_checkpoint(path) -> tuple[ModelDescription, dict, dict[str, np.ndarray]]:
    """Returns (description, config dict, arrays); CheckpointError naming the file and field
    when the file is missing, corrupt or inconsistent."""
    data = read_npz(path, CheckpointError, "checkpoint", MAX_CHECKPOINT_BYTES)
    found = str(data["format"]) if "format" in data else None
    if found != FORMAT:
        if found is not None and found.startswith("sdn-drake-checkpoint-"):
            raise CheckpointError(f"{path}: checkpoint format {found} is not read by this "
                                  f"version of sdn-drake, which reads {FORMAT}; retrain the "
                                  "model (the pipelines write the new format)")
        raise CheckpointError(f"{path}: not an sdn-drake checkpoint (no {FORMAT} format tag)")
    try:
        config = json.loads(str(data["config"]))
    except (KeyError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: config is missing or not JSON ({err})") from err
    except RecursionError as err:
        raise CheckpointError(f"{path}: config is nested too deeply to be a checkpoint's "
                              "config") from err
    description = ModelDescription.from_dict(config, str(path))
    arrays = {k[len("array/"):]: v for k, v in data.items() if k.startswith("array/")}
    expected = description.array_shapes()
    missing = sorted(set(expected) - set(arrays))
    extra = sorted(set(arrays) - set(expected))
    if missing or extra:
        raise CheckpointError(f"{path}: arrays do not fit the config (missing {missing}, "
                              f"unexpected {extra})")
    for name, shape in expected.items():
        value = arrays[name]
        if value.dtype.kind != "f":
            raise CheckpointError(f"{path}: array {name!r} must be real floating point, got "
                                  f"{value.dtype}")
        if value.shape != shape:
            raise CheckpointError(f"{path}: array {name!r} has shape {value.shape}, the config "
                                  f"implies {shape}")
        if not np.all(np.isfinite(value)):
            raise CheckpointError(f"{path}: array {name!r} holds NaN or inf")
    if "encoder.feature_std" in arrays and np.any(arrays["encoder.feature_std"] <= 0):
        raise CheckpointError(f"{path}: array 'encoder.feature_std' must be > 0 (it divides "
                              "the features)")
    return description, config, arrays
