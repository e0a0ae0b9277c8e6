"""Training the image models on demonstrated actions (torch only; no Drake, no goal labels)."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from sdn_drake.laws import PidLawFamily
from sdn_drake.models.image import (CnnSpec, ImageGoalRegressor, ImageMixtureDensityNetwork,
                                    ImageSwitchingDensityNetwork)
from sdn_drake.models.switching import TemperatureSchedule
from sdn_drake.models.training import _batches, sdn_log_likelihood, sdn_mode_log_likelihoods

IMAGE_MODEL_KINDS = ("sdn", "cnn", "mdn")


@dataclass
class ImageTrainingConfig:
    """Hyper-parameters shared by the image SDN and its baselines (the ablation's axes:
    ``batch_size``, ``temperature.anneal``, ``regulariser_weight`` > 0). ``learning_rate_decay``
    is a cosine decay to 0 over the epochs; it sharpens the SDN's switching boundaries (restarts
    at 0.08-0.6 deg without it reached 0.00-0.08 deg with it)."""

    num_modes: int = 5
    epochs: int = 60
    batch_size: int = 8
    learning_rate: float = 1e-3
    temperature: TemperatureSchedule = field(default_factory=lambda: TemperatureSchedule(1.0, 0.1))
    regulariser_weight: float = 1.0
    learning_rate_decay: bool = True
    cnn: CnnSpec = field(default_factory=CnnSpec)

    def __post_init__(self):
        if isinstance(self.temperature, dict):
            self.temperature = TemperatureSchedule(**self.temperature)
        if isinstance(self.cnn, dict):
            self.cnn = CnnSpec.from_json(self.cnn)
        for name in ("num_modes", "epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"ImageTrainingConfig.{name} must be >= 1")
        if not self.learning_rate > 0 or self.regulariser_weight < 0:
            raise ValueError("learning_rate must be > 0 and regulariser_weight >= 0")

    def to_json(self) -> dict:
        d = asdict(self)
        d["cnn"] = self.cnn.to_json()
        return d


def _check(images, states, actions, family: PidLawFamily, image_size: int):
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[1:] != (image_size, image_size, 3) \
            or images.dtype != np.uint8:
        raise ValueError(f"images must be uint8 of shape (N, {image_size}, {image_size}, 3), "
                         f"got {images.dtype} {images.shape}")
    n = family.num_joints
    states = np.asarray(states, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.float64)
    if states.shape != (len(images), 2 * n) or actions.shape != (len(images), n):
        raise ValueError(f"states must be ({len(images)}, {2 * n}) and actions "
                         f"({len(images)}, {n}); got {states.shape} and {actions.shape}")
    for name, a in (("states", states), ("actions", actions)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} hold NaN or inf")
    return images, torch.as_tensor(states), torch.as_tensor(actions)


def implied_references(family: PidLawFamily, states: torch.Tensor, actions: torch.Tensor):
    """The goal each demonstration implies when the gains are known:
    u = kp (q - mu) + kd v  =>  mu = q - (u - kd v) / kp."""
    n = family.num_joints
    kp = torch.as_tensor(family.default("kp"))
    kd = torch.as_tensor(family.default("kd"))
    if torch.any(kp == 0):
        raise ValueError("implied references need non-zero proportional gains")
    return states[:, :n] - (actions - kd * states[:, n:]) / kp


def _kmeans(points: torch.Tensor, k: int, generator: torch.Generator, iterations: int = 20):
    """k-means++ seeding and Lloyd iterations: the label-free start for the modes' goals."""
    picks = [int(torch.randint(len(points), (1,), generator=generator))]
    d2 = ((points - points[picks[0]]) ** 2).sum(-1)
    for _ in range(1, k):
        picks.append(int(torch.multinomial(d2 / d2.sum().clamp_min(1e-300), 1,
                                           generator=generator)))
        d2 = torch.minimum(d2, ((points - points[picks[-1]]) ** 2).sum(-1))
    centres = points[picks].clone()
    for _ in range(iterations):
        assignment = torch.cdist(points, centres).argmin(-1)
        for c in range(k):
            if torch.any(assignment == c):
                centres[c] = points[assignment == c].mean(0)
    return centres


def train_image_model(kind: str, images, states, actions, family: PidLawFamily,
                      config: ImageTrainingConfig = ImageTrainingConfig(), seed: int = 0,
                      progress: str | None = None):
    """Trains an image SDN ("sdn"), CNN regressor ("cnn") or MDN ("mdn") by the likelihood of
    the demonstrated actions under the PD law with the predicted goal.

    Returns (model in eval mode, history with per-epoch nll, regulariser, temperature,
    mode_usage (SDN), and seconds).
    """
    if kind not in IMAGE_MODEL_KINDS:
        raise ValueError(f"kind must be one of {IMAGE_MODEL_KINDS}, got {kind!r}")
    if family.learned != ("reference",):
        raise ValueError("the image models learn the reference (goal) only; the family must "
                         "have learned=('reference',)")
    images, states_t, actions_t = _check(images, states, actions, family, config.cnn.image_size)
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    n = family.num_joints
    q = states_t[:, :n]
    k = config.num_modes
    if kind == "sdn":
        model = ImageSwitchingDensityNetwork(family, k, config.cnn)
        model.mode_parameters.double()
        with torch.no_grad():
            model.mode_parameters.weight.copy_(
                _kmeans(implied_references(family, states_t, actions_t), k, generator).T)
    elif kind == "cnn":
        model = ImageGoalRegressor(family, config.cnn)
        model.output_offset = q.mean(0).clone()
    else:
        model = ImageMixtureDensityNetwork(family, k, config.cnn)
        model.output_offset = q.mean(0).clone()
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    schedule = (torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, config.epochs)
                if config.learning_rate_decay else None)
    prior = torch.full((k,), 1.0 / k, dtype=torch.float64)
    history = {"nll": [], "regulariser": [], "temperature": [], "mode_usage": []}
    start = time.perf_counter()
    for epoch in tqdm(range(config.epochs), desc=progress, disable=progress is None,
                      leave=False):
        temperature = config.temperature(epoch, config.epochs)
        model.train()
        nll_sum = reg_sum = 0.0
        batches = 0
        for idx in _batches(len(images), config.batch_size, generator):
            batch_images = images[idx.numpy()]
            s, a = states_t[idx], actions_t[idx]
            regulariser = torch.zeros((), dtype=torch.float64)
            if kind == "sdn":
                logits, switch, _ = model(batch_images, temperature)
                per_mode = sdn_mode_log_likelihoods(model, s, a)
                ll = torch.logsumexp(torch.log(switch.double() + 1e-12) + per_mode, -1)
                regulariser = -(prior * torch.log(switch.double().mean(0) + 1e-12)).sum()
            elif kind == "cnn":
                ll = sdn_log_likelihood(model, s, a, model(batch_images))
            else:
                logits, references = model(batch_images)
                per_component = torch.stack([sdn_log_likelihood(model, s, a, references[:, c])
                                             for c in range(k)], 1)
                ll = torch.logsumexp(torch.log_softmax(logits.double(), -1) + per_component, -1)
            nll = -ll.mean()
            loss = nll + config.regulariser_weight * regulariser
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            nll_sum += float(nll.detach())
            reg_sum += float(regulariser.detach())
            batches += 1
        if schedule is not None:
            schedule.step()
        history["nll"].append(nll_sum / batches)
        history["regulariser"].append(reg_sum / batches)
        history["temperature"].append(temperature)
        if kind == "sdn":
            model.eval()
            with torch.no_grad():
                usage = torch.bincount(predict_modes(model, images), minlength=k).double()
            history["mode_usage"].append((usage / len(images)).tolist())
    history["seconds"] = time.perf_counter() - start
    model.eval()
    return model, history


def predict_modes(model, images, batch: int = 256) -> torch.Tensor:
    """Argmax mode of an image SDN (or most probable MDN component) for every image."""
    out = []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            if isinstance(model, ImageSwitchingDensityNetwork):
                out.append(model.logits(images[i:i + batch]).argmax(-1))
            else:
                out.append(model(images[i:i + batch])[0].argmax(-1))
    return torch.cat(out)


def predict_goals(model, images, batch: int = 256) -> np.ndarray:
    """(N, n) predicted goal (reference) for every image."""
    out = []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            chunk = images[i:i + batch]
            if isinstance(model, ImageSwitchingDensityNetwork):
                out.append(model.mode_table()[model.logits(chunk).argmax(-1)])
            elif isinstance(model, ImageGoalRegressor):
                out.append(model(chunk))
            else:
                logits, references = model(chunk)
                out.append(references[torch.arange(len(chunk)), logits.argmax(-1)])
    return torch.cat(out).numpy()


def image_training_nll(model: ImageSwitchingDensityNetwork, images, states, actions) -> float:
    """Mean negative log marginal likelihood (nats per frame) with the softmax switch: the
    label-free score for choosing among image SDN restarts."""
    _, states_t, actions_t = _check(images, states, actions, model.family, model.cnn.image_size)
    model.eval()
    total = 0.0
    with torch.no_grad():
        for i in range(0, len(images), 256):
            logits = model.logits(images[i:i + 256]).double()
            per_mode = sdn_mode_log_likelihoods(model, states_t[i:i + 256], actions_t[i:i + 256])
            total += float(torch.logsumexp(torch.log_softmax(logits, -1) + per_mode, -1).sum())
    return -total / len(images)
