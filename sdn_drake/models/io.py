"""Saving trained torch models as checkpoints, and loading them back into torch."""

from importlib.metadata import PackageNotFoundError, version

import torch

from sdn_drake.checkpoint import CheckpointError, ModelDescription, read_checkpoint, \
    write_checkpoint
from sdn_drake.models.networks import MODEL_CLASSES, SwitchingDensityNetwork


def package_version() -> str:
    try:
        return version("sdn-drake")
    except PackageNotFoundError:
        return "unknown"


def describe(model) -> ModelDescription:
    """The checkpoint description of a trained model."""
    if isinstance(model, SwitchingDensityNetwork):
        num_modes, target = model.num_modes, "law"
    else:
        num_modes, target = getattr(model, "num_components", 1), model.target
    return ModelDescription(model.kind, model.encoder.spec, model.family, num_modes, target)


def save_model(model, path, training: dict | None = None):
    """Writes ``model`` (any model of :mod:`sdn_drake.models.networks`) and everything needed
    to use it to ``path``; ``training`` (seed, config, seconds, ...) is stored beside it."""
    write_checkpoint(path, describe(model), {k: v.detach().cpu().numpy()
                                             for k, v in model.state_dict().items()},
                     training, package_version())


def build_model(description: ModelDescription):
    """An untrained torch module of the described architecture."""
    cls = MODEL_CLASSES[description.model]
    if description.model == "sdn":
        return cls(description.encoder, description.family, description.num_modes)
    if description.model == "mdn":
        return cls(description.encoder, description.family, description.num_modes,
                   description.target)
    return cls(description.encoder, description.family, description.target)


def load_model(path):
    """Rebuilds the torch module of a checkpoint (eval mode). Returns (model, config)."""
    description, config, arrays = read_checkpoint(path)
    model = build_model(description)
    try:
        model.load_state_dict({k: torch.as_tensor(v) for k, v in arrays.items()})
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit the {description.model} "
                              f"architecture in its config ({err})") from err
    return model.eval(), config
