"""Saving trained torch models as checkpoints, and loading them back into torch."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

import torch

from sdn_drake.checkpoint import CheckpointError, read_checkpoint, write_checkpoint
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.networks import (FullyConnectedPolicy, MixtureDensityNetwork,
                                       SwitchingDensityNetwork)


def package_version() -> str:
    try:
        return version("sdn-drake")
    except PackageNotFoundError:
        return "unknown"


def save_model(model, path, family: PidLawFamily, training: dict | None = None):
    """Writes ``model`` (SDN, FC or MDN; state or image input) and everything needed to use
    it to ``path``."""
    from sdn_drake.models.image import (ImageGoalRegressor, ImageMixtureDensityNetwork,
                                        ImageSwitchingDensityNetwork)

    if isinstance(model, (ImageSwitchingDensityNetwork, ImageGoalRegressor,
                          ImageMixtureDensityNetwork)):
        kind = {ImageSwitchingDensityNetwork: "sdn", ImageGoalRegressor: "cnn",
                ImageMixtureDensityNetwork: "mdn"}[type(model)]
        config = {"kind": kind, "observation": "image", "cnn": model.cnn.to_json(),
                  "family": family.to_json(), "training": training or {},
                  "package_version": package_version()}
        if kind == "sdn":
            config["num_modes"] = model.num_modes
        if kind == "mdn":
            config["num_components"] = model.num_components
        write_checkpoint(path, config, {k: v.detach().cpu().numpy()
                                        for k, v in model.state_dict().items()})
        return
    def hidden(mlp):
        return [m.out_features for m in mlp if hasattr(m, "out_features")][:-1]

    if isinstance(model, SwitchingDensityNetwork):
        arch = {"kind": "sdn", "num_modes": model.num_modes, "hidden": hidden(model.encoder)}
    elif isinstance(model, FullyConnectedPolicy):
        arch = {"kind": "fc", "hidden": hidden(model.net)}
    elif isinstance(model, MixtureDensityNetwork):
        arch = {"kind": "mdn", "num_components": model.num_components,
                "hidden": hidden(model.net)}
    else:
        raise TypeError(f"cannot save a {type(model).__name__}")
    config = {**arch, "observation": "state", "periodic_features": model.periodic,
              "family": family.to_json(),
              "training": training or {}, "package_version": package_version()}
    arrays = {k: v.detach().cpu().numpy() for k, v in model.state_dict().items()}
    write_checkpoint(path, config, arrays)


def load_model(path):
    """Rebuilds the torch module of a checkpoint (eval mode). Returns (model, config)."""
    config, arrays = read_checkpoint(path)
    family = PidLawFamily.from_json(config["family"])
    kind = config["kind"]
    if config.get("observation") == "image":
        from sdn_drake.models.image import (CnnSpec, ImageGoalRegressor,
                                            ImageMixtureDensityNetwork,
                                            ImageSwitchingDensityNetwork)
        cnn = CnnSpec.from_json(config["cnn"])
        model = {"sdn": lambda: ImageSwitchingDensityNetwork(family, config["num_modes"], cnn),
                 "cnn": lambda: ImageGoalRegressor(family, cnn),
                 "mdn": lambda: ImageMixtureDensityNetwork(family, config["num_components"],
                                                           cnn)}[kind]()
        if kind == "sdn":
            model.mode_parameters.double()
        return _load_weights(model, arrays, path, f"image {kind}"), config
    hidden = tuple(config["hidden"])
    if kind == "sdn":
        model = SwitchingDensityNetwork(family, config["num_modes"], hidden)
    elif kind == "fc":
        model = FullyConnectedPolicy(family.num_joints, config["periodic_features"],
                                     family.action_limit, hidden)
    else:
        model = MixtureDensityNetwork(family.num_joints, config["periodic_features"],
                                      config["num_components"], hidden)
    return _load_weights(model.double(), arrays, path, kind), config


def _load_weights(model, arrays, path, what: str):
    """Loads checkpoint arrays into ``model`` (eval mode), or says why they do not fit."""
    try:
        model.load_state_dict({k: torch.as_tensor(v) for k, v in arrays.items()})
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit the {what} architecture in its "
                              f"config ({err})") from err
    return model.eval()
