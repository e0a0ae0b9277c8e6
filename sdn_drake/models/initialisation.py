"""Label-free starts for the bias-free layer of an SDN, chosen by the law family.

What a good start is depends on what the family learns, not on what the switch reads:

- ``"local_fit"`` (gains learned, reference fixed): K laws that are each right somewhere.
  The law is fitted by least squares around random anchor states (their nearest
  demonstrations in standardised state-feature space), and K candidates are picked greedily,
  each explaining the most demonstrations the others do not.
- ``"implied_goals"`` (reference learned, gains fixed and non-zero): with known gains every
  demonstration implies a goal, mu = q - (u - kd v) / kp; k-means++ and Lloyd iterations on
  those (the best of several seedings) give K goals.
- ``"random"``: gains ~ N(0, init_gain_std^2), references at demonstrated positions.

Noise, where learned, starts at ``init_noise`` (N·m). ``"auto"`` picks the first strategy that
fits the family. Only states and actions are used, never the teacher's mode labels.
"""

import math

import torch

from sdn_drake.checks import at_least, one_of, positive, require
from sdn_drake.features import state_features
from sdn_drake.laws import PidLawFamily, wrap_angle
from sdn_drake.models.encoders import standardisation

STRATEGIES = ("auto", "local_fit", "implied_goals", "random")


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


def applicable_strategy(family: PidLawFamily, requested: str) -> str:
    """The strategy ``requested`` resolves to for ``family`` (ValueError if it cannot apply)."""
    gains_learned = any(name in family.learned for name in _GAINS)
    local = gains_learned and "reference" not in family.learned
    implied = ("reference" in family.learned and not gains_learned
               and bool(all(family.default("kp") != 0)))
    if requested == "auto":
        return "local_fit" if local else "implied_goals" if implied else "random"
    if requested == "local_fit" and not local:
        raise ValueError("init 'local_fit' needs a family that learns gains with a fixed "
                         "reference")
    if requested == "implied_goals" and not implied:
        raise ValueError("init 'implied_goals' needs a family that learns the reference with "
                         "fixed, non-zero proportional gains")
    if requested not in STRATEGIES:
        raise ValueError(f"init must be one of {STRATEGIES}, got {requested!r}")
    return requested


def initial_mode_parameters(family: PidLawFamily, states, actions, num_modes: int, settings,
                            generator: torch.Generator) -> torch.Tensor:
    """(K, P) packed law parameters to start the bias-free layer from.

    ``settings`` holds ``init``, ``init_gain_std``, ``init_noise``, ``init_neighbours`` and
    ``init_candidates`` (an :class:`~sdn_drake.models.training.SdnConfig`).
    """
    strategy = applicable_strategy(family, settings.init)
    n, k = family.num_joints, num_modes
    local = goals = None
    if strategy == "local_fit":
        local = local_law_fit(family, states, actions, k, settings, generator)
    elif strategy == "implied_goals":
        goals = goal_clusters(family, implied_references(family, states, actions), k,
                              generator)
    columns = []
    for name in family.learned:
        if name == "reference":
            if goals is None:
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


def _least_squares(design: torch.Tensor, target: torch.Tensor) -> torch.Tensor | None:
    """argmin_x |design x - target|^2 through the normal equations, None when design's
    columns are linearly dependent. The Gram matrix is summed elementwise, which gives the
    same bits at every call: LAPACK's least squares on the tall matrix (MKL's) did not (its
    results moved by ~1e-16 with the arrays' memory addresses, and training carried that to
    the printed digits of the pendulum's certificate). A few neighbours' (kp, kd) columns are
    well conditioned enough for this."""
    gram = (design[:, :, None] * design[:, None, :]).sum(0)
    solution, info = torch.linalg.solve_ex(gram, (design * target[:, None]).sum(0))
    return solution if int(info) == 0 and torch.isfinite(solution).all() else None


def _local_gain_fit(family: PidLawFamily, states, actions, neighbours: torch.Tensor):
    """Least-squares gains (kp, kd per joint) of the law on unsaturated neighbours, with the
    family's fixed reference, and the residual spread (N·m); None when too few samples are
    unsaturated or their columns are linearly dependent."""
    n = family.num_joints
    limits = family.limit_vector
    fixed = _fixed_parameters(family, states.dtype)
    q, v, u = states[neighbours, :n], states[neighbours, n:], actions[neighbours]
    e = q - fixed["reference"]
    wrap = torch.as_tensor(family.wrap_mask)
    e = torch.where(wrap, wrap_angle(e), e)
    gains, residuals = {}, []
    for j in range(n):
        keep = torch.ones(len(u), dtype=torch.bool) if limits is None else (
            u[:, j].abs() < limits[j] - 1e-6)
        names = [name for name in ("kp", "kd") if name in family.learned]
        if keep.sum() < 2 * len(names) or not names:
            return None
        columns = {"kp": e[keep, j], "kd": v[keep, j]}
        design = torch.stack([columns[name] for name in names], 1)
        target = u[keep, j] - sum(fixed[name][j] * columns[name]
                                  for name in ("kp", "kd") if name not in names)
        solution = _least_squares(design, target)
        if solution is None:
            return None
        residuals.append(target - design @ solution)
        for name, value in zip(names, solution):
            gains.setdefault(name, fixed[name].clone())[j] = value
    spread = float(torch.cat(residuals).abs().median()) * 1.4826 + 1e-9   # robust std
    return gains, spread


def _explained(family: PidLawFamily, states, actions, gains, tolerance):
    """Which samples a candidate law explains: within ``tolerance`` of an unsaturated action,
    or beyond the limit on the side of a saturated one."""
    n = family.num_joints
    params = _fixed_parameters(family, states.dtype)
    params.update(gains)
    mean = family.action_mean_torch(params, states[:, :n], states[:, n:])
    ok = (mean - actions).abs() <= tolerance
    if family.limit_vector is not None:
        limit = torch.as_tensor(family.limit_vector, dtype=states.dtype)
        upper = actions >= limit - 1e-6
        lower = actions <= -limit + 1e-6
        ok = torch.where(upper, mean >= limit - tolerance, ok)
        ok = torch.where(lower, mean <= -limit + tolerance, ok)
    return ok.all(-1)


def local_law_fit(family: PidLawFamily, states, actions, num_modes: int, settings,
                  generator: torch.Generator):
    """K gain dicts, each a law fitted around one of ``init_candidates`` anchors and picked
    greedily to explain the most demonstrations; None when fewer than K could be fitted."""
    mean, std = standardisation(states, family.wrap_mask)
    features = (state_features(states, family.wrap_mask) - mean) / std
    anchors = torch.randint(len(states), (settings.init_candidates,), generator=generator)
    candidates, spreads = [], []
    for anchor in anchors:
        d2 = ((features - features[anchor]) ** 2).sum(-1)
        neighbours = torch.topk(-d2, min(settings.init_neighbours, len(states))).indices
        fit = _local_gain_fit(family, states, actions, neighbours)
        if fit is not None:
            gains, spread = fit
            candidates.append(gains)
            spreads.append(spread)
    if len(candidates) < num_modes:
        return None
    tolerance = 3.0 * float(torch.tensor(spreads).median())
    explained = torch.stack([_explained(family, states, actions, g, tolerance)
                             for g in candidates])                      # (C, N)
    covered = torch.zeros(len(states), dtype=torch.bool)
    chosen = []
    for _ in range(num_modes):
        gain = (explained & ~covered).sum(-1)
        if chosen:
            gain[chosen] = -1
        best = int(gain.argmax())
        chosen.append(best)
        covered |= explained[best]
    return [candidates[c] for c in chosen]
