"""Training the SDN and its baselines on demonstrations (torch only; no Drake).

``train_sdn(demos, family, encoder, config, seed)`` and ``train_baseline(kind, demos, family,
encoder, config, seed)`` take a :class:`~sdn_drake.demonstrations.Demonstrations`, the law
family, an encoder spec (what the model reads: the joint state or the camera image), a config
and a seed, and return the trained module and its per-epoch history. The teacher's mode labels
are never read: identification, initialisation and the choice among restarts use only states,
actions (and images).
"""

import copy
from dataclasses import dataclass, field

import numpy as np
import torch

from sdn_drake.checks import Checked, at_least, non_negative, one_of, positive, require
from sdn_drake.demonstrations import DemonstrationError, Demonstrations
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.encoders import StateEncoderSpec
from sdn_drake.models.engine import fit
from sdn_drake.models.initialisation import (LawSamples, applicable_strategy, check_settings,
                                             initial_mode_parameters)
from sdn_drake.models.networks import (TARGETS, MixtureDensityNetwork, Regressor,
                                       SwitchingDensityNetwork, law_log_likelihood,
                                       mixture_log_likelihood)
from sdn_drake.models.switching import TemperatureSchedule

BASELINE_KINDS = ("regressor", "mdn")
RELAXATIONS = ("likelihood", "parameters")


@dataclass
class SdnConfig(Checked):
    """Hyper-parameters of an SDN and its training.

    ``regulariser_weight`` weighs the batch cross-entropy between the mean switch and
    ``mode_prior`` (uniform when None); 0 disables it. ``init`` chooses the start of the
    bias-free layer (see :mod:`sdn_drake.models.initialisation`; ``"auto"`` lets the law family
    decide); ``init_gain_std`` (N·m per unit error) and ``init_noise`` (N·m) are the random
    start's scales, ``init_candidates`` and ``init_neighbours`` the local fit's.
    ``learning_rate_decay`` applies a cosine decay to 0 over the epochs. ``steps_per_epoch``
    caps the Adam steps of an epoch (each a random part of the data; None: one pass), so the
    training budget is ``epochs x steps_per_epoch`` steps whatever the number of samples.

    ``relaxation`` says where the relaxed (soft) switch y acts during training:

    - ``"parameters"``: the paper's literal form, one law with parameters W y (a blend of the
      modes' parameters), loss -log p(u | W y);
    - ``"likelihood"``: a blend of the modes' likelihoods, loss -log sum_k y_k p(u | W e_k).

    Both equal -log p(u | active law) when y is one-hot (tau -> 0, and at inference); with
    ``hard_switch`` (one-hot forward, straight-through gradient) the likelihood relaxation uses
    sum_k y_k log p(u | W e_k), which has the same value and a finite gradient. The second
    never evaluates a law that no mode owns, so pump and spin (opposite signs of the same gain)
    cannot merge into one averaged law; on the pendulum it is the one that identifies all three
    laws.
    """

    num_modes: int = 3
    epochs: int = 300
    batch_size: int = 256
    learning_rate: float = 1e-2
    learning_rate_decay: bool = True
    temperature: TemperatureSchedule = field(default_factory=TemperatureSchedule)
    hard_switch: bool = False
    relaxation: str = "likelihood"
    regulariser_weight: float = 0.1
    mode_prior: list[float] | None = None
    init: str = "auto"
    init_gain_std: float = 1.0
    init_noise: float = 0.5
    init_neighbours: int = 200
    init_candidates: int = 24
    steps_per_epoch: int | None = None

    def validate(self):
        at_least(self, 1, "epochs", "batch_size", "num_modes")
        if self.steps_per_epoch is not None:
            at_least(self, 1, "steps_per_epoch")
        positive(self, "learning_rate")
        check_settings(self)
        one_of(self, "relaxation", RELAXATIONS)
        non_negative(self, "regulariser_weight")
        if self.mode_prior is not None:
            self.mode_prior = [float(p) for p in self.mode_prior]
            prior = np.asarray(self.mode_prior)
            require(self, len(prior) == self.num_modes and bool(np.all(prior > 0))
                    and abs(prior.sum() - 1) <= 1e-6, "mode_prior",
                    f"{self.num_modes} positive numbers summing to 1")


@dataclass
class BaselineConfig(Checked):
    """Hyper-parameters of the baselines: the regressor (``target="action"``: the paper's FC
    policy, fitted by squared error; ``"law"``: the CNN of the inspection task, by likelihood)
    and the MDN (``num_components`` Gaussians over the action, or sets of law parameters)."""

    epochs: int = 150
    batch_size: int = 256
    learning_rate: float = 1e-2
    learning_rate_decay: bool = False
    num_components: int = 3          # MDN only
    target: str = "action"

    def validate(self):
        at_least(self, 1, "epochs", "batch_size", "num_components")
        positive(self, "learning_rate")
        one_of(self, "target", TARGETS)


class TrainingData:
    """Demonstrations as training tensors: observations for the encoder (the states, or the
    uint8 images), states and actions in float64, and the law inputs: what the family's law
    reads besides the state (the PID integral history, or a linear family's features),
    computed once per demonstration set (:func:`law_inputs`)."""

    def __init__(self, demos: Demonstrations, family, encoder):
        if demos.num_joints != family.num_joints:
            raise DemonstrationError(f"demonstrations have {demos.num_joints} joints, the law "
                                     f"family {family.num_joints}")
        if demos.actions.shape[1] != family.num_actions:
            raise DemonstrationError(f"demonstrations have {demos.actions.shape[1]} action "
                                     f"columns, the law family {family.num_actions} actuators")
        self.states = torch.as_tensor(demos.states)
        self.actions = torch.as_tensor(demos.actions)
        self.law_inputs = law_inputs(family, demos)
        if encoder.type == "image":
            if demos.images is None:
                raise DemonstrationError("an image model needs demonstrations with images")
            size = encoder.image_size
            if demos.images.shape[1:] != (size, size, 3):
                raise DemonstrationError(f"images are {demos.images.shape[1:]}, the encoder "
                                         f"reads ({size}, {size}, 3)")
            self.images = demos.images
        else:
            self.images = None
        self.eval_batch = 256 if encoder.type == "image" else (
            None if len(self.states) <= STATE_EVAL_CHUNK else STATE_EVAL_CHUNK)

    def __len__(self) -> int:
        return len(self.states)

    def observations(self, idx):
        return self.states[idx] if self.images is None else self.images[idx.numpy()]

    def batch(self, idx):
        """(observations, states, actions, law inputs) of the samples ``idx``."""
        return (self.observations(idx), self.states[idx], self.actions[idx],
                select_inputs(self.law_inputs, idx))

    def subset(self, count: int) -> "TrainingData":
        """These data, or (more than ``count`` samples) ``count`` of them evenly spaced: for
        per-epoch statistics whose cost should not grow with the samples."""
        if len(self) <= count:
            return self
        rows = torch.linspace(0, len(self) - 1, count).round().long()
        part = copy.copy(self)
        part.states, part.actions = self.states[rows], self.actions[rows]
        part.law_inputs = select_inputs(self.law_inputs, rows)
        part.images = None if self.images is None else self.images[rows.numpy()]
        return part

    def chunks(self):
        """Index ranges covering every sample, in evaluation-sized chunks."""
        step = self.eval_batch or len(self)
        for i in range(0, len(self), step):
            yield torch.arange(i, min(i + step, len(self)))


STATE_EVAL_CHUNK = 65_536
"""Samples per evaluation pass of a state model (one pass when there are fewer), which bounds
the evaluation's memory on long logs."""
USAGE_SAMPLES = 10_000
"""Samples the per-epoch mode usage is counted on (all of them when there are fewer)."""
_LAW_INPUTS_CACHE: dict = {}
_LAW_INPUTS_CACHE_SIZE = 8


def law_inputs(family, demos: Demonstrations):
    """The family's law inputs for every sample of ``demos`` as torch tensors (a tuple, or
    None). Plant terms (a linear family's energy and PFL) cost tens of microseconds a sample,
    so the last few sets' inputs are kept, keyed by the family and the states' bytes (the K
    search builds the same sets for many fits)."""
    import hashlib
    import json

    from sdn_drake.config import config_to_dict
    if not getattr(family, "needs_plant", False):
        inputs = family.law_inputs(demos.states, demos.episode)
        return None if inputs is None else tuple(None if a is None else torch.as_tensor(a)
                                                 for a in inputs)
    key = (type(family).__name__, json.dumps(config_to_dict(family), sort_keys=True),
           hashlib.sha1(demos.states.tobytes()).hexdigest(),
           hashlib.sha1(demos.episode.tobytes()).hexdigest())
    if key not in _LAW_INPUTS_CACHE:
        inputs = family.law_inputs(demos.states, demos.episode)
        if len(_LAW_INPUTS_CACHE) >= _LAW_INPUTS_CACHE_SIZE:
            _LAW_INPUTS_CACHE.pop(next(iter(_LAW_INPUTS_CACHE)))
        _LAW_INPUTS_CACHE[key] = None if inputs is None else tuple(
            None if a is None else torch.as_tensor(a) for a in inputs)
    return _LAW_INPUTS_CACHE[key]


def select_inputs(inputs, index):
    """Law inputs (a tuple of tensors, None entries kept, or None) at ``index`` (any index
    torch takes: a batch of samples, or ``(slice(None), None)`` to broadcast over modes)."""
    return None if inputs is None else tuple(None if a is None else a[index] for a in inputs)


def mean_negative_log_likelihood(model, data: TrainingData) -> float:
    """Mean negative log-likelihood (nats per sample) of the demonstrations under ``model``.

    For an SDN this is the switching model's marginal likelihood with the softmax switch,
    -log sum_k softmax(logits)_k p(u | law k): the label-free score used to choose among
    restarts. (The likelihood under the hard argmax switch is a poor score: one sample on the
    wrong side of a switching surface costs thousands of nats under a law with small noise, so
    it favours collapsed models whose laws are all broad.)
    """
    model.eval()
    with torch.no_grad():
        ll = torch.cat([model.log_likelihood(*data.batch(idx)) for idx in data.chunks()])
    return float(-ll.mean())


def predict_modes(model: SwitchingDensityNetwork, data: TrainingData) -> torch.Tensor:
    """Argmax mode of every sample."""
    with torch.no_grad():
        return torch.cat([model.logits(data.observations(idx)).argmax(-1)
                          for idx in data.chunks()])


def train_sdn(demos: Demonstrations, family: PidLawFamily, encoder=None,
              config: SdnConfig | None = None, seed: int = 0, progress: str | None = None):
    """Fits a SwitchingDensityNetwork to demonstrations by maximum likelihood.

    Args:
        demos: the demonstrations (with images for an image encoder).
        family: the PID law family of every mode.
        encoder: what the switch reads (default: a StateEncoderSpec).
        config: an SdnConfig (default: SdnConfig()).
        progress: a tqdm label, or None for no bar.
    Returns:
        (model in eval mode, history): per-epoch lists ``nll``, ``regulariser``,
        ``temperature``, ``mode_usage`` (K fractions of argmax assignments), ``seconds``,
        ``final_nll`` (the restart score, :func:`mean_negative_log_likelihood`) and ``start``
        (the label-free start of the laws that ran, see
        :mod:`~sdn_drake.models.initialisation`).
    """
    encoder = StateEncoderSpec() if encoder is None else encoder
    config = SdnConfig() if config is None else config
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    data = TrainingData(demos, family, encoder)
    k = config.num_modes
    model = SwitchingDensityNetwork(encoder, family, k, config.hard_switch)
    if encoder.type == "state":
        model.encoder.fit_normalisation(data.states)
    with torch.no_grad():
        model.mode_parameters.weight.copy_(initial_mode_parameters(
            LawSamples(family, data.states, data.actions, data.law_inputs), k, config,
            generator).T)
    prior = (torch.full((k,), 1.0 / k, dtype=torch.float64) if config.mode_prior is None
             else torch.tensor(config.mode_prior, dtype=torch.float64))

    def batch_loss(idx, temperature):
        observations, states, actions, inputs = data.batch(idx)
        _, switch, packed = model(observations, temperature)
        # (Each use casts the switch on its own: an image encoder's switch is float32, and
        # one shared cast would sum the two gradients in another order.)
        if config.relaxation == "parameters":
            ll = law_log_likelihood(family, states, actions, packed, inputs)
        elif config.hard_switch:
            # One-hot forward: sum_k y_k log p(u | law k) is the active law's log-likelihood,
            # and its straight-through gradient stays finite (log(y + 1e-12) has 1e12 at 0).
            ll = (switch.double() * model.mode_log_likelihoods(states, actions, inputs)).sum(-1)
        else:
            ll = mixture_log_likelihood(torch.log(switch.double() + 1e-12),
                                        model.mode_log_likelihoods(states, actions, inputs))
        nll = -ll.mean()
        regulariser = -(prior * torch.log(switch.double().mean(0) + 1e-12)).sum()
        return nll + config.regulariser_weight * regulariser, {"nll": nll,
                                                               "regulariser": regulariser}

    usage_data = data.subset(USAGE_SAMPLES)

    def mode_usage():
        usage = torch.bincount(predict_modes(model, usage_data), minlength=k).double()
        return {"mode_usage": (usage / len(usage_data)).tolist()}

    history = fit(model, batch_loss, len(data), epochs=config.epochs,
                  batch_size=config.batch_size, learning_rate=config.learning_rate,
                  learning_rate_decay=config.learning_rate_decay, generator=generator,
                  temperature=config.temperature, after_epoch=mode_usage, progress=progress,
                  steps_per_epoch=config.steps_per_epoch)
    history["final_nll"] = mean_negative_log_likelihood(model, data)
    history["start"] = applicable_strategy(family, config.init)
    return model, history


def law_output_offset(family: PidLawFamily, states) -> torch.Tensor:
    """The constant a law-target baseline adds to its outputs: the mean demonstrated position
    for a learned reference, 0 for the other learned parameters (so the network starts near
    a plausible law)."""
    n = family.num_joints
    return torch.cat([states[:, :n].mean(0) if name == "reference"
                      else torch.zeros(n, dtype=states.dtype) for name in family.learned])


def train_baseline(kind: str, demos: Demonstrations, family: PidLawFamily, encoder=None,
                   config: BaselineConfig | None = None, seed: int = 0,
                   progress: str | None = None):
    """Fits a baseline: ``kind`` "regressor" (the FC / CNN policy) or "mdn".

    Returns (model in eval mode, history with per-epoch ``loss`` (squared error, action
    regressor) or ``nll`` (the others), and ``seconds``).
    """
    if kind not in BASELINE_KINDS:
        raise ValueError(f"kind must be one of {BASELINE_KINDS}, got {kind!r}")
    encoder = StateEncoderSpec() if encoder is None else encoder
    config = BaselineConfig() if config is None else config
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    data = TrainingData(demos, family, encoder)
    if kind == "regressor":
        model = Regressor(encoder, family, config.target)
    else:
        model = MixtureDensityNetwork(encoder, family, config.num_components, config.target)
    if encoder.type == "state":
        model.encoder.fit_normalisation(data.states)
    if config.target == "law":
        model.output_offset = law_output_offset(family, data.states)
    squared_error = kind == "regressor" and config.target == "action"

    def batch_loss(idx, temperature):
        observations, states, actions, inputs = data.batch(idx)
        if squared_error:
            loss = ((model(observations) - actions) ** 2).mean()
            return loss, {"loss": loss}
        nll = -model.log_likelihood(observations, states, actions, inputs).mean()
        return nll, {"nll": nll}

    history = fit(model, batch_loss, len(data), epochs=config.epochs,
                  batch_size=config.batch_size, learning_rate=config.learning_rate,
                  learning_rate_decay=config.learning_rate_decay, generator=generator,
                  progress=progress)
    return model, history

