"""Identification metrics against the teacher's ground truth (evaluation only)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from sdn_drake.laws import PidLawFamily

GAIN_NAMES = ("kp", "kd", "ki")


def best_mode_matching(predicted, truth, num_predicted: int, num_true: int) -> dict[int, int]:
    """The assignment learned mode -> teacher mode maximising agreement (Hungarian algorithm)."""
    counts = np.zeros((num_predicted, num_true))
    np.add.at(counts, (np.asarray(predicted), np.asarray(truth)), 1)
    rows, cols = linear_sum_assignment(-counts)
    return {int(r): int(c) for r, c in zip(rows, cols)}


def mode_agreement(predicted, truth, num_predicted: int, num_true: int) -> float:
    """Fraction of samples whose learned mode maps to the teacher's under the best matching."""
    matching = best_mode_matching(predicted, truth, num_predicted, num_true)
    mapped = np.array([matching.get(int(p), -1) for p in predicted])
    return float(np.mean(mapped == np.asarray(truth)))


def gain_vector(family: PidLawFamily, packed) -> np.ndarray:
    """The law's gains [kp, kd, ki] (3n) of one mode."""
    params = family.unpack(packed)
    return np.concatenate([params[name] for name in GAIN_NAMES])


def gain_relative_errors(family: PidLawFamily, learned_table, teacher_table,
                         matching: dict[int, int]) -> dict[int, float]:
    """||K_learned - K_teacher|| / ||K_teacher|| for each matched learned mode."""
    errors = {}
    for learned_mode, teacher_mode in matching.items():
        k_learned = gain_vector(family, learned_table[learned_mode])
        k_teacher = gain_vector(family, teacher_table[teacher_mode])
        errors[learned_mode] = float(np.linalg.norm(k_learned - k_teacher)
                                     / max(np.linalg.norm(k_teacher), 1e-12))
    return errors
