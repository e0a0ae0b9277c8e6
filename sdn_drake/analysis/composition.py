"""Do the learned modes compose? Energy effect of each law, and the balance funnel along
swing-ups (Burridge et al. 1999's sequential composition)."""

from dataclasses import asdict, dataclass

import numpy as np
from tqdm import tqdm

from sdn_drake.analysis.certificates import Certificate
from sdn_drake.diagrams.pendulum import PendulumClosedLoop
from sdn_drake.pendulum import GYM_PENDULUM, upright_error
from sdn_drake.policy import Policy
from sdn_drake.systems.learned import SdnController


@dataclass
class Composition:
    """Fractions are of grid states or of switches; None where there is nothing to count.

    Attributes:
        balance_mode: the learned mode analysed as balance.
        grid_balance_inside: of the grid states where the SDN picks balance, the fraction
            inside the balance certificate.
        grid_inside_picked_balance: of the certified grid states, the fraction where the SDN
            picks balance.
        swing_up_episodes: SDN closed loops simulated (20 Hz, Drake).
        switches_into_balance: switches into the balance mode over those episodes.
        switches_inside: the fraction of those switches that land inside the certificate.
        switches_reaching: the fraction that reach the certificate before leaving balance.
        episodes_balanced: the fraction of episodes that end balanced (within 0.05 rad and
            0.1 rad/s of upright).
    """

    balance_mode: int
    grid_balance_inside: float | None
    grid_inside_picked_balance: float | None
    swing_up_episodes: int
    switches_into_balance: int
    switches_inside: float | None
    switches_reaching: float | None
    episodes_balanced: float

    def to_dict(self) -> dict:
        return asdict(self)


def energy_effect(policy: Policy, mode: int, grid_states, spec=GYM_PENDULUM) -> dict:
    """Sign of dE/dt = theta_dot * u over the states where the SDN picks ``mode``."""
    in_mode = policy.mode(grid_states) == mode
    if not np.any(in_mode):
        return {"states": 0, "effect": "unused"}
    states = grid_states[in_mode]
    law = policy.parameters(mode)
    u = policy.family.action(law, states[:, :1], states[:, 1:])[:, 0]
    power = states[:, 1] * u
    moving = np.abs(states[:, 1]) > 1e-9
    positive = float(np.mean(power[moving] > 0))
    negative = float(np.mean(power[moving] < 0))
    effect = "injects" if positive >= 0.9 else "removes" if negative >= 0.9 else "holds"
    return {"states": int(in_mode.sum()), "fraction_injecting": positive,
            "fraction_removing": negative, "effect": effect}


def sequential_composition(policy: Policy, balance_mode: int, cert: Certificate, grid_states,
                           initial_states, spec=GYM_PENDULUM, progress: str | None = None,
                           rollout=None) -> Composition:
    """Do the learned modes compose (Burridge et al. 1999)?

    - On the grid: the fraction of states where the SDN picks the balance mode that lie inside
      the balance mode's certified region.
    - Along swing-ups: SDN closed loops (SdnController, 20 Hz) from ``initial_states``; at every
      switch into the balance mode, is the state inside the certificate, and does the trajectory
      reach the certificate before it leaves the balance mode? Do the episodes end balanced
      (within 0.05 rad and 0.1 rad/s of upright)?

    ``rollout(x0)`` simulates one SDN episode (default: a new SDN closed loop).
    """
    picks_balance = policy.mode(grid_states) == balance_mode
    inside = cert.contains(grid_states)
    rollout = rollout or PendulumClosedLoop(SdnController(policy), spec).rollout
    entries, entries_inside, entries_reaching, balanced = 0, 0, 0, 0
    for x0 in tqdm(initial_states, desc=progress, disable=progress is None, leave=False,
                   unit="episode"):
        r = rollout(x0)
        is_balance = r.modes == balance_mode
        inside_now = cert.contains(r.states)
        switch_in = np.flatnonzero(is_balance[1:] & ~is_balance[:-1]) + 1
        entries += len(switch_in)
        entries_inside += int(np.sum(inside_now[switch_in]))
        for start in switch_in:
            leaves = np.flatnonzero(~is_balance[start:])
            stop = start + (leaves[0] if len(leaves) else len(is_balance) - start)
            entries_reaching += int(inside_now[start:stop].any())
        end = r.states[-1]
        balanced += int(abs(upright_error(end[0])) < 0.05 and abs(end[1]) < 0.1)

    def fraction(count, total):
        return count / total if total else None

    return Composition(
        balance_mode=balance_mode,
        grid_balance_inside=fraction(int(np.sum(inside[picks_balance])), int(picks_balance.sum())),
        grid_inside_picked_balance=fraction(int(np.sum(picks_balance[inside])), int(inside.sum())),
        swing_up_episodes=len(initial_states), switches_into_balance=entries,
        switches_inside=fraction(entries_inside, entries),
        switches_reaching=fraction(entries_reaching, entries),
        episodes_balanced=balanced / len(initial_states))
