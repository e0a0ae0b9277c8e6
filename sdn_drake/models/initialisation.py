"""Label-free starts for the bias-free layer of an SDN, chosen by the law family.

What a good start is depends on what the family learns, not on what the switch reads:

- ``"local_fit"`` (PID gains learned around a fixed reference; any linear family): K laws that
  are each right somewhere. The law is fitted by least squares around random anchor states
  (their nearest demonstrations in standardised state-feature space), and K candidates are
  picked greedily, each explaining the most demonstrations the others do not.
- ``"local_affine"`` (PID gains and references learned together): the same, with the local fit
  affine, u = kp (q - q_anchor) + kd v + c per joint: the reference is q_anchor - c / kp
  (c / (kp + ki dt L) with an integral term), so several setpoints with unknown gains start
  from where the demonstrations imply them.
- ``"implied_goals"`` (reference learned, gains fixed and non-zero): with known gains every
  demonstration implies a goal, mu = q - (u - kd v) / kp; k-means++ and Lloyd iterations on
  those (the best of several seedings) give K goals.
- ``"fixed_laws"`` (only the noise learned): every mode starts at the family's fixed law.
- ``"random"``: gains ~ N(0, init_gain_std^2), references at demonstrated positions; only when
  asked for (``init: random``).

Noise, where learned, starts at ``init_noise`` (N·m), or for a linear family's local fits at
each law's residual spread (at least the family's ``min_noise``). ``"auto"`` picks the strategy that fits
the family; no start falls back to another: one that cannot fit K laws raises
:class:`StartError`. Only states and actions are used, never the teacher's mode labels.
"""

import math
from typing import NamedTuple

import torch

from sdn_drake.checks import at_least, one_of, positive, require
from sdn_drake.families import StartError
from sdn_drake.features import state_features
from sdn_drake.laws import PidLawFamily, wrap_angle
from sdn_drake.linear_laws import LinearLawFamily, PFL_BIAS, PFL_PREFIX, law_mean
from sdn_drake.models.encoders import standardisation

STRATEGIES = ("auto", "local_fit", "local_affine", "implied_goals", "fixed_laws", "random")
STRATEGY_TEXT = {
    "local_fit": "local least-squares fits of each law around random anchor states, the K "
                 "that explain the most demonstrations picked greedily",
    "local_affine": "local affine least-squares fits (gains and setpoint) around random "
                    "anchor states, the K that explain the most demonstrations picked greedily",
    "implied_goals": "k-means of the goals the demonstrations imply with the fixed gains",
    "fixed_laws": "the family's fixed law in every mode (only the noise is learned)",
    "random": "random gains and references at demonstrated positions (init: random)",
}
"""What each start does, in words (the reports')."""


def check_settings(settings):
    """ValueError naming the config class and the field unless ``settings``' start fields are
    valid: ``init`` one of :data:`STRATEGIES`, ``init_gain_std`` and ``init_noise`` > 0,
    ``init_neighbours`` >= 2 and ``init_candidates`` >= ``num_modes``."""
    one_of(settings, "init", STRATEGIES)
    positive(settings, "init_gain_std", "init_noise")
    at_least(settings, 2, "init_neighbours")
    require(settings, settings.init_candidates >= settings.num_modes, "init_candidates",
            f">= num_modes ({settings.num_modes})")


_GAINS = ("kp", "kd", "ki")


def _auto_strategy(family) -> str:
    learned = [name for name in family.learned if name != "log_noise"]
    if not learned:
        return "fixed_laws"
    if isinstance(family, LinearLawFamily):
        return "local_fit"
    gains_learned = any(name in family.learned for name in _GAINS)
    if "reference" not in family.learned:
        return "local_fit"
    if gains_learned:
        return "local_affine"
    if not bool(all(family.default("kp") != 0)):
        raise StartError("the family learns the reference with kp fixed at 0 on some joint, "
                         "where the reference does not enter the law; learn kp too, or fix "
                         "the reference")
    return "implied_goals"


def applicable_strategy(family, requested: str) -> str:
    """The strategy ``requested`` resolves to for ``family`` (ValueError if it cannot apply)."""
    if requested not in STRATEGIES:
        raise ValueError(f"init must be one of {STRATEGIES}, got {requested!r}")
    if requested == "random":
        return requested
    if requested == "auto":
        return _auto_strategy(family)
    try:
        fits = _auto_strategy(family) == requested
    except StartError:
        fits = False
    if not fits:
        needs = {"local_fit": "a family that learns gains with a fixed reference (or a linear "
                              "family)",
                 "local_affine": "a PID family that learns gains and the reference together",
                 "implied_goals": "a family that learns the reference with fixed, non-zero "
                                  "proportional gains",
                 "fixed_laws": "a family that learns only the noise"}[requested]
        raise ValueError(f"init {requested!r} needs {needs}")
    return requested


class LawSamples(NamedTuple):
    """The demonstrations as a start reads them: every mode's law family, the states (N, 2n)
    and actions (N, m) as tensors, and the family's law inputs
    (:class:`~sdn_drake.models.training.TrainingData`'s; needed by linear families and
    integral terms, else None)."""

    family: object
    states: torch.Tensor
    actions: torch.Tensor
    law_inputs: object = None


def initial_mode_parameters(samples: LawSamples, num_modes: int, settings,
                            generator: torch.Generator) -> torch.Tensor:
    """(K, P) packed law parameters to start the bias-free layer from.

    ``settings`` holds ``init``, ``init_gain_std``, ``init_noise``, ``init_neighbours`` and
    ``init_candidates`` (an :class:`~sdn_drake.models.training.SdnConfig`). Raises StartError
    when the start cannot fit K laws.
    """
    family, states, actions, _ = samples
    strategy = applicable_strategy(family, settings.init)
    if isinstance(family, LinearLawFamily):
        return _linear_start(samples, num_modes, settings, generator, strategy)
    n, k = family.num_joints, num_modes
    local = goals = None
    if strategy == "local_fit":        # gains about the samples' own references: no inputs
        local = local_law_fit(samples._replace(law_inputs=None), k, settings, generator)
    elif strategy == "local_affine":
        local = local_law_fit(samples, k, settings, generator, affine=True)
    elif strategy == "implied_goals":
        goals = goal_clusters(family, implied_references(family, states, actions), k,
                              generator)
    columns = []
    for name in family.learned:
        if name == "reference":
            if local is not None:
                columns.append(torch.stack([law["reference"] for law in local]))
            elif goals is None:
                picks = torch.randint(len(states), (k,), generator=generator)
                columns.append(states[picks, :n])
            else:
                columns.append(goals)
        elif name == "log_noise":
            columns.append(torch.full((k, n), math.log(settings.init_noise), dtype=states.dtype))
        else:
            column = settings.init_gain_std * torch.randn(k, n, generator=generator,
                                                          dtype=states.dtype)
            for mode in range(k):
                if local is not None and name in local[mode]:
                    column[mode] = local[mode][name]
            columns.append(column)
    return torch.cat(columns, dim=1)


def implied_references(family: PidLawFamily, states, actions):
    """The goal each demonstration implies when the gains are known:
    u = kp (q - mu) + kd v  =>  mu = q - (u - kd v) / kp."""
    n = family.num_joints
    kp = torch.as_tensor(family.default("kp"))
    kd = torch.as_tensor(family.default("kd"))
    if torch.any(kp == 0):
        raise ValueError("implied references need non-zero proportional gains")
    return states[:, :n] - (actions - kd * states[:, n:]) / kp


def goal_clusters(family: PidLawFamily, goals: torch.Tensor, k: int,
                  generator: torch.Generator) -> torch.Tensor:
    """K cluster centres of implied goals (N, n). On joints whose error wraps, goals are
    points on the circle: clustered as (cos, sin) and returned as angles in [-pi, pi), so a
    cluster across the +-pi seam stays one cluster."""
    mask = torch.as_tensor(family.wrap_mask)
    if not mask.any():
        return kmeans(goals, k, generator)
    embedded = torch.cat([torch.cos(goals[:, mask]), torch.sin(goals[:, mask]),
                          goals[:, ~mask]], 1)
    centres = kmeans(embedded, k, generator)
    w = int(mask.sum())
    result = torch.empty(k, goals.shape[1], dtype=goals.dtype)
    result[:, mask] = torch.atan2(centres[:, w:2 * w], centres[:, :w])
    result[:, ~mask] = centres[:, 2 * w:]
    return result


KMEANS_SEEDINGS = 10
"""k-means++ seedings tried by :func:`kmeans`."""
KMEANS_IMPROVEMENT = 1e-3
"""The share of the first seeding's inertia by which another must be lower to replace it."""


def kmeans(points: torch.Tensor, k: int, generator: torch.Generator, iterations: int = 20,
           seedings: int = KMEANS_SEEDINGS):
    """K centres: k-means++ seeding and Lloyd iterations, ``seedings`` times, keeping the
    centres of least inertia (summed squared distance to the nearest centre).

    One seeding can settle in a poor local optimum: D² seeding favours outliers, such as the
    goals implied by a demonstration jammed against an obstacle, and a centre started there
    leaves the main clusters merged. The first seeding draws from ``generator`` (so training
    goes on with the draws it always had); the others from a generator of their own, seeded
    from ``generator``'s seed. Another seeding replaces the first only where its inertia is
    lower by more than :data:`KMEANS_IMPROVEMENT` of it: a better optimum, not the same one
    reached by another path or with the centres in another order.
    (Written in torch rather than with ``scipy.cluster.vq`` so that every run is reproducible
    digit for digit from the training's seed.)
    """
    def inertia(centres):
        return float(torch.cdist(points, centres).min(-1).values.pow(2).sum())

    best = _lloyd(points, k, generator, iterations)
    threshold = inertia(best) * (1 - KMEANS_IMPROVEMENT)
    others = torch.Generator().manual_seed(generator.initial_seed() + 1)
    for _ in range(seedings - 1):
        centres = _lloyd(points, k, others, iterations)
        if inertia(centres) < threshold:
            best, threshold = centres, inertia(centres) * (1 - KMEANS_IMPROVEMENT)
    return best


def _lloyd(points: torch.Tensor, k: int, generator: torch.Generator, iterations: int):
    """One k-means++ seeding (drawn from ``generator``) and ``iterations`` Lloyd steps."""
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


def _fixed_parameters(family: PidLawFamily, dtype) -> dict:
    params = family.unpack_torch(torch.zeros(1, family.num_learned, dtype=dtype))
    return {name: value[0] for name, value in params.items()}


def _least_squares(design: torch.Tensor, target: torch.Tensor,
                   ridge: float = 0.0) -> torch.Tensor | None:
    """argmin_x |design x - target|^2 (+ ridge * trace-scaled |x|^2) through the normal
    equations, None when design's columns are linearly dependent. The Gram matrix is summed
    elementwise, which gives the same bits at every call: LAPACK's least squares on the tall
    matrix (MKL's) did not (its results moved by ~1e-16 with the arrays' memory addresses, and
    training carried that to the printed digits of the pendulum's certificate). A few
    neighbours' (kp, kd) columns are well conditioned enough for this; the linear families'
    wider designs add a small ridge."""
    gram = (design[:, :, None] * design[:, None, :]).sum(0)
    if ridge:
        gram = gram + ridge * torch.diagonal(gram).mean() * torch.eye(len(gram),
                                                                      dtype=gram.dtype)
    solution, info = torch.linalg.solve_ex(gram, (design * target[:, None]).sum(0))
    return solution if int(info) == 0 and torch.isfinite(solution).all() else None


def _fit_varying_columns(design: torch.Tensor, target: torch.Tensor, solve):
    """``solve(design, target)`` on the columns that are not all zero; a column that is (a
    state that never varies near the anchor) gets the minimum-norm weight 0, which the
    identification's doubts then name as undetermined. None where ``solve`` gives None."""
    varying = design.abs().amax(0) > 0
    if bool(varying.all()):
        return solve(design, target)
    solution = torch.zeros(design.shape[1], dtype=design.dtype)
    if bool(varying.any()):
        part = solve(design[:, varying], target)
        if part is None:
            return None
        solution[varying] = part
    return solution


def _local_gain_fit(family: PidLawFamily, states, actions, neighbours: torch.Tensor,
                    affine: bool = False, history=None):
    """Least-squares gains (kp, kd, and ki with an integral term, per joint) of the law on
    unsaturated neighbours, with the family's fixed reference or (``affine``) the reference
    fitted too, and the residual spread (N·m); None when too few samples are unsaturated or
    their columns are linearly dependent."""
    n = family.num_joints
    limits = family.limit_vector
    fixed = _fixed_parameters(family, states.dtype)
    q, v, u = states[neighbours, :n], states[neighbours, n:], actions[neighbours]
    wrap = torch.as_tensor(family.wrap_mask)
    # The affine fit measures positions from the first neighbour (the anchor): e = q - anchor.
    origin = q[0] if affine else fixed["reference"]
    e = q - origin
    e = torch.where(wrap, wrap_angle(e), e)
    names = [name for name in _GAINS if name in family.learned
             and (name != "ki" or family.has_integral)] if affine or family.has_integral         else [name for name in ("kp", "kd") if name in family.learned]
    integral = None
    if family.has_integral and history is not None:
        total, count = history[0][neighbours], history[1][neighbours]
        integral = family.dt * (total - count[:, None] * origin)
    gains, residuals, references = {}, [], origin.clone()
    for j in range(n):
        keep = torch.ones(len(u), dtype=torch.bool) if limits is None else (
            u[:, j].abs() < limits[j] - 1e-6)
        if keep.sum() < 2 * (len(names) + affine) or not (names or affine):
            return None
        columns = {"kp": e[keep, j], "kd": v[keep, j]}
        if integral is not None:
            columns["ki"] = integral[keep, j]
        used = [name for name in names if name in columns]
        design = [columns[name] for name in used]
        if affine:
            design.append(torch.ones(int(keep.sum()), dtype=states.dtype))
        design = torch.stack(design, 1)
        target = u[keep, j] - sum(fixed[name][j] * columns[name]
                                  for name in columns if name not in used)
        solution = _fit_varying_columns(design, target, _least_squares)
        if solution is None:
            return None
        residuals.append(target - design @ solution)
        for name, value in zip(used, solution):
            gains.setdefault(name, fixed[name].clone())[j] = value
        if affine:
            kp = gains["kp"][j] if "kp" in gains else fixed["kp"][j]
            ki = gains["ki"][j] if "ki" in gains else fixed["ki"][j]
            stiffness = kp + ki * family.dt * family.integral_window
            if abs(float(stiffness)) > 1e-9:
                references[j] = origin[j] - solution[-1] / stiffness
    if affine:
        gains["reference"] = torch.where(wrap, wrap_angle(references), references)
    spread = float(torch.cat(residuals).abs().median()) * 1.4826 + 1e-9   # robust std
    return gains, spread


def _explained(mean, actions, limit, tolerance):
    """Which samples a candidate law's mean explains: within ``tolerance`` of an unsaturated
    action, or beyond the limit on the side of a saturated one."""
    ok = (mean - actions).abs() <= tolerance
    if limit is not None:
        limit = torch.as_tensor(limit, dtype=actions.dtype)
        upper = actions >= limit - 1e-6
        lower = actions <= -limit + 1e-6
        ok = torch.where(upper, mean >= limit - tolerance, ok)
        ok = torch.where(lower, mean <= -limit + tolerance, ok)
    return ok.all(-1)


def _pid_mean(family: PidLawFamily, states, gains, history):
    n = family.num_joints
    params = _fixed_parameters(family, states.dtype)
    params.update(gains)
    total, count = history if history is not None else (None, None)
    return family.action_mean_torch(params, states[:, :n], states[:, n:], total, count)


def _neighbourhoods(family, states, settings, generator):
    """The nearest ``init_neighbours`` demonstrations (standardised state features) of each
    of ``init_candidates`` random anchors, the anchor first."""
    mean, std = standardisation(states, family.wrap_mask)
    features = (state_features(states, family.wrap_mask) - mean) / std
    anchors = torch.randint(len(states), (settings.init_candidates,), generator=generator)
    for anchor in anchors:
        d2 = ((features - features[anchor]) ** 2).sum(-1)
        yield torch.topk(-d2, min(settings.init_neighbours, len(states))).indices


def _greedy_cover(explained: torch.Tensor, num_modes: int) -> list[int]:
    """K candidates (rows of ``explained`` (C, N)), each explaining the most samples the
    earlier picks do not."""
    covered = torch.zeros(explained.shape[1], dtype=torch.bool)
    chosen = []
    for _ in range(num_modes):
        gain = (explained & ~covered).sum(-1)
        if chosen:
            gain[chosen] = -1
        best = int(gain.argmax())
        chosen.append(best)
        covered |= explained[best]
    return chosen


def _too_few(fitted: int, num_modes: int, settings) -> StartError:
    return StartError(f"the local least-squares start fitted a law around only {fitted} of "
                      f"{settings.init_candidates} anchor states, fewer than the {num_modes} "
                      f"modes (too few unsaturated demonstrations near them, or their "
                      f"features do not vary): raise init_candidates or init_neighbours, or "
                      f"ask for init: random")


def local_law_fit(samples: LawSamples, num_modes: int, settings, generator: torch.Generator,
                  affine: bool = False):
    """K gain dicts (with ``reference`` when ``affine``) of the samples' PID family, each a law
    fitted around one of ``init_candidates`` anchors and picked greedily to explain the most
    demonstrations; StartError when fewer than K could be fitted."""
    family, states, actions, law_inputs = samples
    candidates, spreads = [], []
    for neighbours in _neighbourhoods(family, states, settings, generator):
        fit = _local_gain_fit(family, states, actions, neighbours, affine, law_inputs)
        if fit is not None:
            gains, spread = fit
            candidates.append(gains)
            spreads.append(spread)
    if len(candidates) < num_modes:
        raise _too_few(len(candidates), num_modes, settings)
    tolerance = 3.0 * float(torch.tensor(spreads).median())
    explained = torch.stack([_explained(_pid_mean(family, states, g, law_inputs), actions,
                                        family.limit_vector, tolerance)
                             for g in candidates])                      # (C, N)
    return [candidates[c] for c in _greedy_cover(explained, num_modes)]


# --------------------------------------------------------------------------- linear families
_LINEAR_RIDGE = 1e-9
"""The local fits' ridge, relative to the Gram matrix's mean diagonal: it settles the weights
of features that a small neighbourhood cannot tell apart, and changes no well-posed fit."""


def _linear_design(family: LinearLawFamily, law_inputs, index):
    """(design (B, m, W), fixed part (B, m)) of the law at samples ``index``: u = design w +
    fixed, w the learned weights but the noise, in packing order."""
    direct, pfl, gain, bias = (None if a is None else a[index] for a in law_inputs)
    batch, m = len(index), family.num_actions
    blocks, fixed = [], torch.zeros(batch, m, dtype=direct.dtype if direct is not None
                                    else pfl.dtype)
    eye = torch.eye(m, dtype=fixed.dtype)
    for term in family.terms[:-1]:                     # every term but log_noise
        if term in family.features:
            value = direct[:, family.features.index(term)]
            block = value[:, None, None] * eye                         # (B, m, m)
        elif term == PFL_BIAS:
            block = bias[:, :, None] * eye
        else:
            value = pfl[:, family.pfl_features.index(term[len(PFL_PREFIX):])]
            block = gain * value[:, None, None]                        # u_a = sum_b A_ab w_b
        if term in family.fixed:
            fixed = fixed + (block * torch.as_tensor(family.default(term))).sum(-1)
        else:
            blocks.append(block)
    return torch.cat(blocks, -1), fixed


def _linear_mean(family: LinearLawFamily, law_inputs, weights: torch.Tensor):
    """The law's mean at every sample for learned weights (noise excluded) ``weights``."""
    params = family.unpack_torch(torch.cat([weights, torch.zeros(
        family.num_learned - len(weights), dtype=weights.dtype)]))
    return law_mean(family, params, law_inputs)


def _linear_start(samples: LawSamples, num_modes, settings, generator, strategy):
    family, states, actions, _ = samples
    m, k = family.num_actions, num_modes
    noise_learned = "log_noise" in family.learned
    width = family.num_learned - (m if noise_learned else 0)
    noise = torch.full((k, m), settings.init_noise, dtype=states.dtype)
    if strategy == "random":
        table = settings.init_gain_std * torch.randn(k, width, generator=generator,
                                                     dtype=states.dtype)
    elif strategy == "fixed_laws":
        table = torch.zeros(k, 0, dtype=states.dtype)
    else:
        weights, spreads = _linear_local_fit(samples, k, settings, generator)
        table = torch.stack(weights)
        noise = torch.stack(spreads).clamp_min(family.min_noise)
    if noise_learned:
        table = torch.cat([table, torch.log(noise)], 1)
    return table


def _linear_local_fit(samples: LawSamples, num_modes, settings, generator):
    """(K learned weight vectors (noise excluded), K per-actuator noise spreads): least-squares
    fits of the law on the unsaturated actions around anchors, the K that best explain the
    demonstrations picked greedily (:func:`_likelihood_cover`), refined by
    :func:`_refit_assigned`; each law's spread is that of its residuals on the samples it
    explains best (the noise's start)."""
    family, states, actions, law_inputs = samples
    limits = family.limit_vector
    candidates, spreads = [], []
    for neighbours in _neighbourhoods(family, states, settings, generator):
        design, fixed = _linear_design(family, law_inputs, neighbours)
        keep = _unsaturated(actions[neighbours], limits)
        rows, wanted = design[keep], (actions[neighbours] - fixed)[keep]
        if len(rows) < 2 * design.shape[-1]:
            continue
        solution = _scaled_least_squares(rows, wanted)
        if solution is None:
            continue
        candidates.append(solution)
        spreads.append(float((wanted - rows @ solution).abs().median()) * 1.4826)
    if len(candidates) < num_modes:
        raise _too_few(len(candidates), num_modes, settings)
    residuals = torch.stack([_censored_residual(_linear_mean(family, law_inputs, w), actions,
                                                limits) for w in candidates])       # (C, N)
    chosen = _likelihood_cover(residuals, torch.tensor(spreads).clamp_min(family.min_noise),
                               actions, num_modes)
    weights = [candidates[c] for c in chosen]
    every = torch.arange(len(states))
    design, fixed = _linear_design(family, law_inputs, every)
    target = actions - fixed
    unsaturated = _unsaturated(actions, limits)

    def refit(rows):
        keep = unsaturated[rows]
        return _scaled_least_squares(design[rows][keep], target[rows][keep])

    def residual(w):
        return _censored_residual(_linear_mean(family, law_inputs, w), actions, limits)
    weights, assignment = _refit_assigned(weights, residual, refit)
    spreads = []
    for k, w in enumerate(weights):
        # each actuator's robust spread on the law's unsaturated samples: the noise's start
        mean = _linear_mean(family, law_inputs, w)
        mine = (assignment == k)[:, None] & unsaturated
        spreads.append(torch.stack([
            (actions[mine[:, a], a] - mean[mine[:, a], a]).abs().median() * 1.4826
            if mine[:, a].sum() >= 2 else torch.tensor(settings.init_noise, dtype=mean.dtype)
            for a in range(family.num_actions)]))
    return weights, spreads


def _unsaturated(actions, limits):
    """(N, m) bool: the actions strictly inside the actuator limits."""
    if limits is None:
        return torch.ones_like(actions, dtype=torch.bool)
    return actions.abs() < torch.as_tensor(limits, dtype=actions.dtype) - 1e-6


def _censored_residual(mean, actions, limits):
    """(N,) residual of a law's mean against the actions, summed over actuators: |u - mean|,
    and at a limit how far the mean falls short of it (0 beyond it: a censored observation)."""
    residual = (mean - actions).abs()
    if limits is not None:
        limit = torch.as_tensor(limits, dtype=actions.dtype)
        upper, lower = actions >= limit - 1e-6, actions <= -limit + 1e-6
        residual = torch.where(upper, (limit - mean).clamp_min(0), residual)
        residual = torch.where(lower, (mean + limit).clamp_min(0), residual)
    return residual.sum(-1)


def _scaled_least_squares(design, target):
    """:func:`_least_squares` on columns scaled to unit RMS (a small ridge on the scaled
    problem), an all-zero column weighted 0 (:func:`_fit_varying_columns`); None where the
    fit is not finite."""
    def solve(columns, wanted):
        scale = columns.pow(2).mean(0).sqrt()
        solution = _least_squares(columns / scale, wanted, _LINEAR_RIDGE)
        return None if solution is None else solution / scale
    return _fit_varying_columns(design, target, solve)


def _likelihood_cover(residuals, spreads, actions, num_modes: int) -> list[int]:
    """K candidates picked greedily, each adding the most log-likelihood to the samples'
    best explanation so far: a sample's log-likelihood under candidate c is that of a
    Gaussian of the candidate's spread at its residual, and never less than under one broad
    Gaussian of the actions' spread (so an outlier costs a candidate a bounded amount)."""
    sigma = spreads[:, None]
    log_likelihood = -0.5 * (residuals / sigma) ** 2 - torch.log(sigma)
    broad = actions.std(0).sum().clamp_min(1e-12)
    best = torch.full((residuals.shape[1],), float(-0.5 * 9.0 - torch.log(broad)),
                      dtype=residuals.dtype)
    chosen = []
    for _ in range(num_modes):
        gain = torch.maximum(log_likelihood, best).sum(-1)
        if chosen:
            gain[chosen] = -torch.inf
        pick = int(gain.argmax())
        chosen.append(pick)
        best = torch.maximum(best, log_likelihood[pick])
    return chosen


REFIT_ROUNDS = 20


def _refit_assigned(laws: list, residual, refit):
    """(laws, assignment): rounds of hard-assignment refits (k-planes regression): every
    sample goes to the law of least residual, every law is refitted by least squares on its
    samples, until no sample changes law (at most :data:`REFIT_ROUNDS`). A law left with too
    few samples to refit keeps its fit. ``residual(law)`` -> (N,); ``refit(rows)`` -> a law
    or None."""
    assignment = None
    for _ in range(REFIT_ROUNDS):
        new = torch.stack([residual(law) for law in laws]).argmin(0)
        if assignment is not None and torch.equal(new, assignment):
            break
        assignment = new
        for k in range(len(laws)):
            rows = torch.nonzero(assignment == k).flatten()
            if len(rows) >= 2 * len(laws[k]):
                fitted = refit(rows)
                if fitted is not None:
                    laws[k] = fitted
    return laws, torch.stack([residual(law) for law in laws]).argmin(0)
