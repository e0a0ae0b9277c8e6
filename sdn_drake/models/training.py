"""Training loops for the SDN and the baselines (torch only; no Drake).

Every trainer takes arrays (states, actions, and for integral families the position history),
a config dataclass and a seed, and returns the trained module and a per-epoch history. The
teacher's mode labels are not an argument of any of them.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from sdn_drake.laws import PidLawFamily, censored_normal_log_prob
from sdn_drake.models.networks import (FullyConnectedPolicy, MixtureDensityNetwork,
                                       SwitchingDensityNetwork)
from sdn_drake.models.switching import TemperatureSchedule


@dataclass
class SdnConfig:
    """Hyper-parameters of an SDN and its training.

    ``regulariser_weight`` weighs the batch cross-entropy between the mean switch and
    ``mode_prior`` (uniform when None); 0 disables it. ``init_gain_std`` (N·m per unit error) and
    ``init_noise`` (N·m) initialise the bias-free layer; learned references start at states drawn
    from the data. With ``init="local_fit"`` the gains instead start at K of
    ``init_candidates`` least-squares fits of the law to the ``init_neighbours`` demonstrations
    nearest random anchor states, chosen to explain the most data between them (no labels: a law
    that is right somewhere
    is a better start than a random one; see ``_local_law_initialisation``). ``learning_rate_decay`` applies a cosine decay to 0.

    ``relaxation`` says where the relaxed (soft) switch y acts during training:

    - ``"parameters"``: the paper's literal form, one law with parameters W y (a blend of the
      modes' parameters), loss -log p(u | W y);
    - ``"likelihood"``: a blend of the modes' likelihoods, loss -log sum_k y_k p(u | W e_k).

    Both equal -log p(u | active law) when y is one-hot (tau -> 0, and at inference). The second
    never evaluates a law that no mode owns, so pump and spin (opposite signs of the same gain)
    cannot merge into one averaged law; on the pendulum it is the one that identifies all three
    laws (see the pendulum report).
    """

    num_modes: int = 3
    hidden: tuple[int, ...] = (16, 16, 16)
    epochs: int = 300
    batch_size: int = 256
    learning_rate: float = 1e-2
    temperature: TemperatureSchedule = field(default_factory=TemperatureSchedule)
    hard_switch: bool = False
    relaxation: str = "likelihood"
    regulariser_weight: float = 0.1
    mode_prior: tuple[float, ...] | None = None
    init_gain_std: float = 1.0
    init_noise: float = 0.5
    init: str = "local_fit"
    init_neighbours: int = 200
    init_candidates: int = 24
    learning_rate_decay: bool = True

    def __post_init__(self):
        if isinstance(self.temperature, dict):
            self.temperature = TemperatureSchedule(**self.temperature)
        self.hidden = tuple(self.hidden)
        if self.mode_prior is not None:
            self.mode_prior = tuple(self.mode_prior)
        for name in ("epochs", "batch_size", "num_modes"):
            if getattr(self, name) < 1:
                raise ValueError(f"SdnConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("learning_rate", "init_gain_std", "init_noise"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SdnConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.init not in ("local_fit", "random"):
            raise ValueError(f"SdnConfig.init must be 'local_fit' or 'random', got {self.init!r}")
        if self.init_candidates < self.num_modes:
            raise ValueError("SdnConfig.init_candidates must be >= num_modes")
        if self.init_neighbours < 2:
            raise ValueError("SdnConfig.init_neighbours must be >= 2")
        if self.relaxation not in ("likelihood", "parameters"):
            raise ValueError(f"SdnConfig.relaxation must be 'likelihood' or 'parameters', "
                             f"got {self.relaxation!r}")
        if self.regulariser_weight < 0:
            raise ValueError("SdnConfig.regulariser_weight must be >= 0")
        if self.mode_prior is not None:
            prior = np.asarray(self.mode_prior)
            if len(prior) != self.num_modes or np.any(prior <= 0) or abs(prior.sum() - 1) > 1e-6:
                raise ValueError(f"SdnConfig.mode_prior must be {self.num_modes} positive "
                                 f"numbers summing to 1, got {self.mode_prior}")

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class BaselineConfig:
    """Hyper-parameters of the FC and MDN baselines."""

    hidden: tuple[int, ...] = (16, 16, 16)
    epochs: int = 150
    batch_size: int = 256
    learning_rate: float = 1e-2
    num_components: int = 3          # MDN only

    def __post_init__(self):
        self.hidden = tuple(self.hidden)
        for name in ("epochs", "batch_size", "num_components"):
            if getattr(self, name) < 1:
                raise ValueError(f"BaselineConfig.{name} must be >= 1")

    def to_json(self) -> dict:
        return asdict(self)


def _check_arrays(states, actions, num_joints: int):
    states = np.asarray(states, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.float64)
    if actions.ndim == 1:
        actions = actions[:, None]
    if states.ndim != 2 or states.shape[1] != 2 * num_joints:
        raise ValueError(f"states must have shape (N, {2 * num_joints}), got {states.shape}")
    if actions.shape != (len(states), num_joints):
        raise ValueError(f"actions must have shape ({len(states)}, {num_joints}), "
                         f"got {actions.shape}")
    for name, a in (("states", states), ("actions", actions)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} hold NaN or inf (first at row "
                             f"{int(np.argwhere(~np.isfinite(a))[0][0])})")
    return torch.as_tensor(states), torch.as_tensor(actions)


def _batches(num: int, batch_size: int, generator: torch.Generator):
    """Shuffled index batches; an incomplete last batch is dropped (``drop_last``), since the
    batch cross-entropy regulariser assumes a batch large enough to show every mode."""
    order = torch.randperm(num, generator=generator)
    stop = max(num - num % batch_size, min(num, batch_size))
    for i in range(0, stop, batch_size):
        yield order[i:i + batch_size]


def _local_gain_fit(model, states, actions, neighbours: torch.Tensor):
    """Least-squares gains (kp, kd per joint) of the law on unsaturated neighbours, with the
    family's fixed reference, and the residual spread (N·m); None when too few samples are
    unsaturated."""
    family = model.family
    n = family.num_joints
    limit = family.action_limit
    fixed = family.unpack_torch(torch.zeros(1, family.num_learned, dtype=states.dtype))
    q, v, u = states[neighbours, :n], states[neighbours, n:], actions[neighbours]
    e = q - fixed["reference"][0]
    if family.wrap_error:
        from sdn_drake.laws import wrap_angle
        e = wrap_angle(e)
    gains, residuals = {}, []
    for j in range(n):
        keep = torch.ones(len(u), dtype=torch.bool) if limit is None else (
            u[:, j].abs() < limit - 1e-6)
        names = [name for name in ("kp", "kd") if name in family.learned]
        if keep.sum() < 2 * len(names) or not names:
            return None
        columns = {"kp": e[keep, j], "kd": v[keep, j]}
        design = torch.stack([columns[name] for name in names], 1)
        target = u[keep, j] - sum(fixed[name][0, j] * columns[name]
                                  for name in ("kp", "kd") if name not in names)
        solution = torch.linalg.lstsq(design, target[:, None]).solution[:, 0]
        residuals.append(target - design @ solution)
        for name, value in zip(names, solution):
            gains.setdefault(name, fixed[name][0].clone())[j] = value
    spread = float(torch.cat(residuals).abs().median()) * 1.4826 + 1e-9   # robust std
    return gains, spread


def _explained(model, states, actions, gains, tolerance):
    """Which samples a candidate law explains: within ``tolerance`` of an unsaturated action,
    or beyond the limit on the side of a saturated one."""
    family = model.family
    n = family.num_joints
    params = family.unpack_torch(torch.zeros(1, family.num_learned, dtype=states.dtype))
    params = {k: v[0] for k, v in params.items()}
    params.update(gains)
    mean = family.action_mean_torch(params, states[:, :n], states[:, n:])
    ok = (mean - actions).abs() <= tolerance
    if family.action_limit is not None:
        limit = family.action_limit
        upper = actions >= limit - 1e-6
        lower = actions <= -limit + 1e-6
        ok = torch.where(upper, mean >= limit - tolerance, ok)
        ok = torch.where(lower, mean <= -limit + tolerance, ok)
    return ok.all(-1)


def _local_law_initialisation(model, states, actions, config: SdnConfig,
                              generator: torch.Generator):
    """K laws, each right somewhere: a label-free start for the bias-free layer.

    Fits the law by least squares around ``config.init_candidates`` random anchor states
    (``init_neighbours`` nearest demonstrations each), then picks K candidates greedily: each
    next one explains the most demonstrations not explained by those already picked. Returns a
    list of K gain dicts (or None where too few candidates could be fitted).
    """
    with torch.no_grad():
        features = model.features(states)
    anchors = torch.randint(len(states), (config.init_candidates,), generator=generator)
    candidates, spreads = [], []
    for anchor in anchors:
        d2 = ((features - features[anchor]) ** 2).sum(-1)
        neighbours = torch.topk(-d2, min(config.init_neighbours, len(states))).indices
        fit = _local_gain_fit(model, states, actions, neighbours)
        if fit is not None:
            gains, spread = fit
            candidates.append(gains)
            spreads.append(spread)
    if len(candidates) < model.num_modes:
        return None
    tolerance = 3.0 * float(torch.tensor(spreads).median())
    explained = torch.stack([_explained(model, states, actions, g, tolerance)
                             for g in candidates])                      # (C, N)
    covered = torch.zeros(len(states), dtype=torch.bool)
    chosen = []
    for _ in range(model.num_modes):
        gain = (explained & ~covered).sum(-1)
        if chosen:
            gain[chosen] = -1
        best = int(gain.argmax())
        chosen.append(best)
        covered |= explained[best]
    return [candidates[c] for c in chosen]


def _init_mode_parameters(model: SwitchingDensityNetwork, states: torch.Tensor,
                          actions: torch.Tensor, config: SdnConfig,
                          generator: torch.Generator):
    family, k, n = model.family, model.num_modes, model.family.num_joints
    local = None
    if config.init == "local_fit" and "reference" not in family.learned:
        local = _local_law_initialisation(model, states, actions, config, generator)
    columns = []
    for name in family.learned:
        if name == "reference":
            picks = torch.randint(len(states), (k,), generator=generator)
            columns.append(states[picks, :n])
        elif name == "log_noise":
            columns.append(torch.full((k, n), math.log(config.init_noise), dtype=states.dtype))
        else:
            column = config.init_gain_std * torch.randn(k, n, generator=generator,
                                                        dtype=states.dtype)
            for mode in range(k):
                if local is not None and name in local[mode]:
                    column[mode] = local[mode][name]
            columns.append(column)
    with torch.no_grad():
        model.mode_parameters.weight.copy_(torch.cat(columns, dim=1).T)


def sdn_log_likelihood(model: SwitchingDensityNetwork, states, actions, switch_packed,
                       history=None):
    """Per-sample log-likelihood of ``actions`` under the laws selected by ``switch_packed``."""
    family = model.family
    n = family.num_joints
    params = family.unpack_torch(switch_packed)
    history_sum, history_count = history if history is not None else (None, None)
    return family.log_likelihood_torch(params, states[:, :n], states[:, n:], actions,
                                       history_sum, history_count)


def sdn_mode_log_likelihoods(model: SwitchingDensityNetwork, states, actions, history=None):
    """(B, K) log-likelihood of every sample under every mode's law."""
    k = model.num_modes
    table = model.mode_parameters.weight.T                       # (K, P)
    b = len(states)
    packed = table[None, :, :].expand(b, k, table.shape[1]).reshape(b * k, -1)
    rep = lambda t: t.repeat_interleave(k, dim=0)
    hist = None if history is None else (rep(history[0]), rep(history[1]))
    return sdn_log_likelihood(model, rep(states), rep(actions), packed, hist).reshape(b, k)


def train_sdn(states, actions, family: PidLawFamily, config: SdnConfig = SdnConfig(),
              seed: int = 0, history=None, progress: str | None = None):
    """Fits a SwitchingDensityNetwork to demonstrations by maximum likelihood.

    Args:
        states: (N, 2n) joint states; actions: (N, n) demonstrated (saturated) actions.
        family: the PID law family of every mode.
        history: (history_sum (N, n), history_count (N,)) for families with an integral term.
        progress: a tqdm label, or None for no bar.
    Returns:
        (model in eval mode, history dict of per-epoch lists: nll, regulariser, temperature,
        mode_usage (K fractions of hard assignments), seconds).
    """
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    states_t, actions_t = _check_arrays(states, actions, family.num_joints)
    if family.has_integral and history is None:
        raise ValueError("this law family has an integral term: pass history=(sum, count)")
    history_t = None if history is None else tuple(torch.as_tensor(np.asarray(h, float))
                                                   for h in history)
    model = SwitchingDensityNetwork(family, config.num_modes, config.hidden,
                                    config.hard_switch).double()
    model.fit_normalisation(states_t)
    _init_mode_parameters(model, states_t, actions_t, config, generator)
    prior = (torch.full((config.num_modes,), 1.0 / config.num_modes, dtype=torch.float64)
             if config.mode_prior is None else torch.tensor(config.mode_prior, dtype=torch.float64))
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    schedule = (torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, config.epochs)
                if config.learning_rate_decay else None)
    log = {"nll": [], "regulariser": [], "temperature": [], "mode_usage": []}
    start = time.perf_counter()
    for epoch in tqdm(range(config.epochs), desc=progress, disable=progress is None,
                      leave=False):
        temperature = config.temperature(epoch, config.epochs)
        model.train()
        nll_sum = reg_sum = 0.0
        batches = 0
        for idx in _batches(len(states_t), config.batch_size, generator):
            hist = None if history_t is None else (history_t[0][idx], history_t[1][idx])
            logits, switch, packed = model(states_t[idx], temperature)
            if config.relaxation == "parameters":
                ll = sdn_log_likelihood(model, states_t[idx], actions_t[idx], packed, hist)
            else:
                per_mode = sdn_mode_log_likelihoods(model, states_t[idx], actions_t[idx], hist)
                ll = torch.logsumexp(torch.log(switch + 1e-12) + per_mode, dim=-1)
            nll = -ll.mean()
            regulariser = -(prior * torch.log(switch.mean(0) + 1e-12)).sum()
            loss = nll + config.regulariser_weight * regulariser
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            nll_sum += float(nll.detach())
            reg_sum += float(regulariser.detach())
            batches += 1
        if schedule is not None:
            schedule.step()
        model.eval()
        with torch.no_grad():
            logits = model.encoder(model.features(states_t))
            usage = torch.bincount(logits.argmax(-1), minlength=config.num_modes).double()
        log["nll"].append(nll_sum / batches)
        log["regulariser"].append(reg_sum / batches)
        log["temperature"].append(temperature)
        log["mode_usage"].append((usage / len(states_t)).tolist())
    log["seconds"] = time.perf_counter() - start
    model.eval()
    return model, log


def sdn_training_nll(model: SwitchingDensityNetwork, states, actions, history=None) -> float:
    """Mean negative log marginal likelihood (nats per sample) of the switching model,
    -log sum_k softmax(logits)_k p(u | law k): the label-free score used to choose among
    restarts.

    (The likelihood under the hard argmax switch is a poor score: one sample on the wrong side
    of a switching surface costs thousands of nats under a law with small noise, so it favours
    collapsed models whose laws are all broad.)
    """
    states_t, actions_t = _check_arrays(states, actions, model.family.num_joints)
    history_t = None if history is None else tuple(torch.as_tensor(np.asarray(h, float))
                                                   for h in history)
    model.eval()
    with torch.no_grad():
        logits = model.encoder(model.features(states_t))
        per_mode = sdn_mode_log_likelihoods(model, states_t, actions_t, history_t)
        return float(-torch.logsumexp(torch.log_softmax(logits, -1) + per_mode, -1).mean())


def _fit(model, loss_fn, num, config: BaselineConfig, generator, progress):
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    log = {"loss": []}
    start = time.perf_counter()
    for _ in tqdm(range(config.epochs), desc=progress, disable=progress is None, leave=False):
        model.train()
        total, batches = 0.0, 0
        for idx in _batches(num, config.batch_size, generator):
            loss = loss_fn(idx)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach())
            batches += 1
        log["loss"].append(total / batches)
    log["seconds"] = time.perf_counter() - start
    model.eval()
    return model, log


def train_fc(states, actions, family: PidLawFamily, config: BaselineConfig = BaselineConfig(),
             seed: int = 0, progress: str | None = None):
    """The fully connected behaviour-cloning baseline (mean squared error on the action)."""
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    states_t, actions_t = _check_arrays(states, actions, family.num_joints)
    model = FullyConnectedPolicy(family.num_joints, family.wrap_error, family.action_limit,
                                 config.hidden).double()
    model.fit_normalisation(states_t)
    return _fit(model, lambda idx: ((model(states_t[idx]) - actions_t[idx]) ** 2).mean(),
                len(states_t), config, generator, progress)


def train_mdn(states, actions, family: PidLawFamily, config: BaselineConfig = BaselineConfig(),
              seed: int = 0, progress: str | None = None):
    """The mixture density baseline: K state-dependent Gaussians, saturation-aware likelihood."""
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    states_t, actions_t = _check_arrays(states, actions, family.num_joints)
    model = MixtureDensityNetwork(family.num_joints, family.wrap_error, config.num_components,
                                  config.hidden).double()
    model.fit_normalisation(states_t)

    def loss(idx):
        logits, means, log_std = model(states_t[idx])
        component_ll = censored_normal_log_prob(means, log_std, actions_t[idx][:, None, :],
                                                family.action_limit).sum(-1)
        return -torch.logsumexp(torch.log_softmax(logits, -1) + component_ll, -1).mean()

    return _fit(model, loss, len(states_t), config, generator, progress)
