"""Choosing the number of modes K from the data (torch only; no Drake).

For K = 1, 2, ... up to ``max_modes`` SDNs are fitted (``restarts`` seeds each) on the
demonstrations less some held-out *episodes* (or pieces of one long episode); each K is scored
on the held-out episodes by its best restart (no labels: the lowest training NLL; for
``closed_loop`` the least closed-loop error, as restarts that tie on likelihood can drive
differently). With ``splits`` > 1 this is repeated on that many disjoint held-out sets
(repeated hold-out: each split fits its own ``restarts`` seeds on the other episodes), and each
K's held-out scores pool the splits' best restarts, so one unlucky split does not decide K. The
chosen K is

- ``criterion="heldout"`` (default): the smallest K whose held-out NLL (nats per sample) is
  within ``tolerance`` of the best K's: a mode must earn its keep on unseen episodes;
- ``criterion="bic"``: the K of least BIC = 2 N NLL_train + p log N (p: the SDN's parameters);
- ``criterion="closed_loop"``: the smallest K whose closed-loop error on the held-out episodes is
  within ``closed_loop_standard_errors`` standard errors of the best K's (the one-standard-error
  rule of Hastie, Tibshirani and Friedman, *The Elements of Statistical Learning*, 7.10: the
  standard error is that of the best K's mean error over the held-out episodes of every split,
  so a larger K must beat a smaller one by more than the episodes' scatter). The errors come from a
  ``rollout(model, heldout)`` callable that the caller supplies, since only it can run the model
  on its plant; it returns one error per held-out episode (with a single one, as when one long
  episode is cut into pieces, the standard error is 0 and the rule takes the least error). The
  suitcase pipeline drives the arm from each held-out episode's first posture, from rendered
  images, and measures how far the arm strays from the demonstration
  (:func:`sdn_drake.tasks.suitcase.heldout_tracking_errors`). A mode must then earn its keep in
  closed loop, where a behaviour-cloned controller is used, not only frame by frame.

The search stops once K is ``patience`` past the K the criterion picks so far. After the
final fit, modes that no demonstration uses (argmax share below ``min_usage``) are dropped by
:func:`drop_unused_modes`, so the model's K is the number of modes the data use.
"""

import copy
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Iterable

import numpy as np
import torch

from sdn_drake.checks import Checked, at_least, non_negative, one_of, require
from sdn_drake.demonstrations import DemonstrationError, Demonstrations
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.networks import SwitchingDensityNetwork
from sdn_drake.models.training import (SdnConfig, TrainingData, mean_negative_log_likelihood,
                                       predict_modes, train_sdn)

CRITERIA = ("heldout", "bic", "closed_loop")


@dataclass
class ModeSelectionConfig(Checked):
    """How ``modes: auto`` searches K (see the module docstring).

    Attributes:
        max_modes: the largest K tried.
        restarts: seeds per K and split in the search.
        splits: disjoint held-out sets each K is scored on (each a ``holdout_fraction`` of
            the episodes; 1: a single hold-out). The search fits ``splits * restarts`` SDNs
            per K.
        epochs: training epochs of each search fit (0: the SdnConfig's).
        holdout_fraction: share of the episodes each held-out set holds (at least one).
        criterion: "heldout", "bic" or "closed_loop".
        tolerance: nats per sample by which a larger K must beat a smaller one (held-out).
        closed_loop_standard_errors: how many standard errors (of the best K's mean
            closed-loop error over the held-out episodes) a smaller K may fall short by and
            still be chosen (closed_loop; 1: the one-standard-error rule, 0: the least error).
        patience: further K tried after the best one before the search stops.
        min_usage: a mode assigned (argmax) fewer than this share of the demonstrations is
            unused and dropped.
    """

    max_modes: int = 6
    restarts: int = 3
    splits: int = 1
    epochs: int = 0
    holdout_fraction: float = 0.25
    criterion: str = "heldout"
    tolerance: float = 0.02
    closed_loop_standard_errors: float = 1.0
    patience: int = 2
    min_usage: float = 0.005

    def validate(self):
        at_least(self, 1, "max_modes", "restarts", "splits", "patience")
        require(self, self.epochs >= 0, "epochs", ">= 0 (0: the sdn epochs)")
        require(self, 0 < self.holdout_fraction < 1, "holdout_fraction", "in (0, 1)")
        one_of(self, "criterion", CRITERIA)
        require(self, 0 <= self.closed_loop_standard_errors < math.inf,
                "closed_loop_standard_errors", "finite and >= 0")
        non_negative(self, "tolerance")
        require(self, 0 <= self.min_usage < 1, "min_usage", "in [0, 1)")


@dataclass
class ModeCount:
    """The score of one K from each split's best restart (by training NLL; by closed-loop
    error for the closed_loop criterion), and every fit's scores (split by split). With one
    split the scores are its best restart's; with several, the held-out NLL and closed-loop
    error pool the splits' held-out samples and episodes, and the training NLL and BIC are the
    mean over the splits."""

    num_modes: int
    train_nll: float            # nats per sample
    heldout_nll: float          # nats per sample on the held-out episodes
    bic_per_sample: float       # BIC / N_train
    used_modes: int             # the most modes a best restart uses on all demonstrations
    restart_train_nll: list[float] = field(default_factory=list)
    restart_heldout_nll: list[float] = field(default_factory=list)
    seconds: float = 0.0
    closed_loop_error: float | None = None      # mean rollout error per held-out episode
    closed_loop_standard_error: float | None = None     # of that mean, over those episodes
    restart_closed_loop_error: list[float] = field(default_factory=list)    # each fit's mean


@dataclass
class ModeSelection:
    """The K-selection curve and the choice."""

    chosen: int
    criterion: str
    tolerance: float            # nats per sample (heldout); standard errors (closed_loop)
    curve: list[ModeCount]
    train_samples: int          # fitted per split (the mean over the splits)
    heldout_samples: int        # held out, all splits together
    heldout_episodes: list[int]     # every split's (the pieces' indices when one was cut up)
    splits: int = 1

    def to_dict(self) -> dict:
        return asdict(self)


MODES_FIELD = {"expected": "'auto' or a whole number >= 1"}
"""The metadata of a config's ``modes`` field (see :mod:`sdn_drake.checks`)."""


def checked_mode_count(value) -> str | int:
    """A config's ``modes``: "auto", or a whole number >= 1 (given as a number or as text)
    returned as an int; ValueError otherwise."""
    text = "" if isinstance(value, bool) or not isinstance(value, (str, int)) \
        else str(value).strip()
    if text != "auto" and not (text.isdigit() and int(text) >= 1):
        raise ValueError(f"modes must be {MODES_FIELD['expected']}, got {value!r}")
    return text if text == "auto" else int(text)


def split_episodes(demos: Demonstrations, fraction: float, seed: int, splits: int = 1,
                   blocks: int = 10) -> list[tuple[Demonstrations, Demonstrations, np.ndarray]]:
    """One (training, held-out, held-out episode labels) per split, each holding out whole
    episodes (a ``fraction`` of them, at least one); the splits' held-out sets are disjoint,
    drawn one after another with ``seed`` (so the first is the same for any ``splits``). A
    single long episode (a tour recorded in one go) is first cut into ``blocks`` contiguous
    pieces of time, and whole pieces are held out."""
    episode = demos.episode
    if len(np.unique(episode)) == 1:
        if len(demos) < 2 * blocks:
            raise DemonstrationError(f"choosing K needs several episodes, or one of at least "
                                     f"{2 * blocks} samples to cut into pieces; got "
                                     f"{len(demos)} samples")
        episode = np.arange(len(demos)) * blocks // len(demos)
    episodes = np.unique(episode)
    count = min(len(episodes) - 1, max(1, round(fraction * len(episodes))))
    if splits * count > len(episodes):
        raise DemonstrationError(f"{splits} disjoint held-out sets of {count} episode(s) need "
                                 f"at least {splits * count} episodes (or pieces); got "
                                 f"{len(episodes)}: lower ModeSelectionConfig.splits or "
                                 f"holdout_fraction")
    rng = np.random.default_rng(seed)
    remaining, result = episodes, []
    for _ in range(splits):
        held = np.sort(rng.choice(remaining, count, replace=False))
        remaining = np.setdiff1d(remaining, held)
        mask = np.isin(episode, held)
        result.append((demos.select(np.flatnonzero(~mask)), demos.select(np.flatnonzero(mask)),
                       held))
    return result


def usage(model: SwitchingDensityNetwork, data: TrainingData) -> np.ndarray:
    """(K,) share of samples assigned (argmax) to each mode."""
    counts = torch.bincount(predict_modes(model, data), minlength=model.num_modes)
    return (counts.double() / len(data)).numpy()


def num_parameters(model: torch.nn.Module) -> int:
    return int(sum(p.numel() for p in model.parameters() if p.requires_grad))


@dataclass(frozen=True)
class FitProblem:
    """What every fit of a K search and of identify's final fits learns from: the
    demonstrations, the law family of every mode, the switch's encoder, and, where the task can
    run a model on its plant, ``rollout(model, heldout)``: the closed-loop errors of a trained
    SDN on the held-out episodes, one per episode (the ``closed_loop`` criterion needs it; any
    criterion records it). Picklable (``rollout`` a module-level function or a
    ``functools.partial`` of one), so that its fits run as worker jobs."""

    demos: Demonstrations
    family: PidLawFamily
    encoder: object
    rollout: Callable | None = None

    def search_fit(self, train: Demonstrations, heldout: Demonstrations, config: SdnConfig,
                   seed: int, min_usage: float) -> dict:
        """One search fit (a worker job): trains on ``train``, scores on ``heldout`` (and, given
        ``rollout``, in closed loop: its errors, checked, and their mean), counts the modes
        that at least ``min_usage`` of all the demonstrations use; plain numbers (no model)."""
        t0 = time.perf_counter()
        model, history = train_sdn(train, self.family, self.encoder, config, seed)
        heldout_nll = mean_negative_log_likelihood(model, TrainingData(heldout, self.family,
                                                                       self.encoder))
        shares = usage(model, TrainingData(self.demos, self.family, self.encoder))
        bic = (2 * len(train) * history["final_nll"]
               + num_parameters(model) * math.log(len(train)))
        errors = None
        if self.rollout is not None:
            errors = episode_errors(self.rollout(model, heldout),
                                    len(np.unique(heldout.episode)))
        return {"num_modes": config.num_modes, "seed": seed, "train_nll": history["final_nll"],
                "heldout_nll": heldout_nll, "heldout_samples": len(heldout),
                "bic_per_sample": bic / len(train),
                "used_modes": int(np.sum(shares >= min_usage)), "closed_loop_errors": errors,
                "closed_loop_error": None if errors is None else float(np.mean(errors)),
                "seconds": time.perf_counter() - t0}

    def final_fit(self, config: SdnConfig, seed: int, min_usage: float, path: str) -> dict:
        """One final fit of ``identify`` on all the demonstrations (a worker job): trained, its
        unused modes dropped (:func:`drop_unused_modes`), saved to ``path``; its seed, marginal
        NLL (nats/sample), modes kept, start and seconds. This module imports neither Drake's
        analysis nor matplotlib, so a worker process stays small."""
        from sdn_drake.config import config_to_dict
        from sdn_drake.models.io import save_model
        t0 = time.perf_counter()
        model, history = train_sdn(self.demos, self.family, self.encoder, config, seed)
        data = TrainingData(self.demos, self.family, self.encoder)
        model, kept = drop_unused_modes(model, data, min_usage)
        nll = mean_negative_log_likelihood(model, data)
        save_model(model, path, {"seed": seed, "config": config_to_dict(config),
                                 "seconds": history["seconds"], "modes_kept": kept})
        return {"seed": seed, "nll": nll, "kept": kept, "start": history["start"],
                "seconds": time.perf_counter() - t0}


def episode_errors(errors, episodes: int) -> list[float]:
    """A rollout's errors as a list, after checking that there is one finite error per
    held-out episode (``episodes`` of them)."""
    errors = np.asarray(errors, dtype=float)
    if errors.shape != (episodes,) or not np.all(np.isfinite(errors)):
        raise ValueError(f"a closed-loop rollout must return one finite error per held-out "
                         f"episode ({episodes}), got {errors!r}")
    return errors.tolist()


def mean_and_standard_error(errors) -> tuple[float, float]:
    """The mean of per-episode errors and its standard error (sample standard deviation /
    sqrt(n); 0 for a single episode, where the rule takes the least error)."""
    errors = np.asarray(errors, dtype=float)
    spread = float(np.std(errors, ddof=1)) if len(errors) > 1 else 0.0
    return float(errors.mean()), spread / math.sqrt(len(errors))


def pooled_count(num_modes: int, fits: list[list[dict]], restart_score: str) -> ModeCount:
    """A K's score from its fits, ``fits[split][restart]``: each split's best restart (least
    ``restart_score``) pooled over the splits (see :class:`ModeCount`)."""
    bests = [min(split, key=lambda r: r[restart_score]) for split in fits]
    every = [r for split in fits for r in split]
    held = sum(b["heldout_samples"] for b in bests)
    error = standard_error = None
    if bests[0]["closed_loop_errors"] is not None:
        error, standard_error = mean_and_standard_error(
            [e for b in bests for e in b["closed_loop_errors"]])
    return ModeCount(
        num_modes, float(np.mean([b["train_nll"] for b in bests])),
        float(sum(b["heldout_nll"] * (b["heldout_samples"] / held) for b in bests)),
        float(np.mean([b["bic_per_sample"] for b in bests])),
        max(b["used_modes"] for b in bests), [r["train_nll"] for r in every],
        [r["heldout_nll"] for r in every], float(sum(r["seconds"] for r in every)),
        error, standard_error,
        [r["closed_loop_error"] for r in every if r["closed_loop_error"] is not None])


def choose_num_modes(curve: list[ModeCount], criterion: str, tolerance: float) -> int:
    """The K the criterion picks from a curve (see the module docstring); ``tolerance`` is the
    criterion's: nats per sample (heldout), standard errors of the best K's mean error
    (closed_loop)."""
    if criterion == "bic":
        return min(curve, key=lambda c: c.bic_per_sample).num_modes
    if criterion == "closed_loop":
        if any(c.closed_loop_error is None or c.closed_loop_standard_error is None
               for c in curve):
            raise ValueError("the closed_loop criterion needs every K's closed-loop error and "
                             "its standard error")
        best = min(curve, key=lambda c: c.closed_loop_error)
        limit = best.closed_loop_error + tolerance * best.closed_loop_standard_error
        return min(c.num_modes for c in curve if c.closed_loop_error <= limit)
    best = min(c.heldout_nll for c in curve)
    return min(c.num_modes for c in curve if c.heldout_nll <= best + tolerance)


def _serial(function: Callable, jobs: Iterable[tuple]):
    for job in jobs:
        yield function(*job)


def select_num_modes(problem: FitProblem, config: SdnConfig, selection: ModeSelectionConfig,
                     seed: int = 0, map_jobs: Callable = _serial,
                     on_count: Callable | None = None) -> ModeSelection:
    """Fits K = 1, 2, ... of ``problem`` (``selection.restarts`` seeds per split, seeds
    ``seed``, ``seed + 1``, ... split after split) and returns the curve and the chosen K.

    ``map_jobs(function, jobs)`` yields ``function(*job)`` in order (default: serially; the
    pipeline passes its worker pool, so the problem must pickle). ``on_count(ModeCount)`` is
    called after each K.
    """
    if selection.criterion == "closed_loop" and problem.rollout is None:
        raise ValueError("ModeSelectionConfig.criterion 'closed_loop' needs a rollout (a task "
                         "that runs the model on its plant, as the suitcase pipeline does); "
                         "use 'heldout' or 'bic' here")
    demos = problem.demos
    tolerance = (selection.closed_loop_standard_errors if selection.criterion == "closed_loop"
                 else selection.tolerance)
    restart_score = "closed_loop_error" if selection.criterion == "closed_loop" else "train_nll"
    splits = split_episodes(demos, selection.holdout_fraction, seed, selection.splits)
    epochs = selection.epochs or config.epochs
    curve: list[ModeCount] = []
    for k in range(1, selection.max_modes + 1):
        settings = copy.deepcopy(config)
        settings.num_modes, settings.epochs = k, epochs
        settings.init_candidates = max(settings.init_candidates, k)
        settings.mode_prior = None
        jobs = [(train, heldout, settings, seed + s * selection.restarts + r,
                 selection.min_usage)
                for s, (train, heldout, _) in enumerate(splits)
                for r in range(selection.restarts)]
        results = list(map_jobs(problem.search_fit, jobs))
        count = pooled_count(k, [results[s * selection.restarts:(s + 1) * selection.restarts]
                                 for s in range(len(splits))], restart_score)
        curve.append(count)
        if on_count is not None:
            on_count(count)
        if k - choose_num_modes(curve, selection.criterion, tolerance) >= selection.patience:
            break
    chosen = choose_num_modes(curve, selection.criterion, tolerance)
    return ModeSelection(chosen, selection.criterion, tolerance, curve,
                         round(np.mean([len(train) for train, _, _ in splits])),
                         sum(len(heldout) for _, heldout, _ in splits),
                         sorted(int(e) for _, _, held in splits for e in held), len(splits))


def drop_unused_modes(model: SwitchingDensityNetwork, data: TrainingData, min_usage: float):
    """A copy of ``model`` without the modes that fewer than ``min_usage`` of the samples use
    (argmax), and the kept modes' old indices. The switch's output layer keeps the kept modes'
    rows, so the argmax among them is unchanged wherever a kept mode won before."""
    shares = usage(model, data)
    kept = [k for k in range(model.num_modes) if shares[k] >= min_usage]
    if not kept:
        kept = [int(np.argmax(shares))]
    if len(kept) == model.num_modes:
        return model, kept
    pruned = SwitchingDensityNetwork(model.encoder.spec, model.family, len(kept),
                                     model.switch.hard)
    state = model.state_dict()
    last = [name for name in state if name.startswith("encoder.net.")][-2:]   # weight, bias
    index = torch.as_tensor(kept)
    new_state = {}
    for name, value in state.items():
        if name in last:
            new_state[name] = value[index].clone()
        elif name == "mode_parameters.weight":
            new_state[name] = value[:, index].clone()
        else:
            new_state[name] = value.clone()
    pruned.load_state_dict(new_state)
    return pruned.eval(), kept
