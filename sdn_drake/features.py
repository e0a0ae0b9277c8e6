"""The map from a joint state to network inputs, shared by training (torch) and inference (numpy).

For a family whose position error wraps (continuous revolute joints), positions enter as
``[cos q, sin q]`` so that the map is continuous on the circle; velocities enter as they are.
The result is then standardised with the training set's mean and standard deviation, which
travel in the checkpoint.
"""

from __future__ import annotations

import numpy as np


def state_features(states, periodic: bool):
    """(..., 2n) states -> (..., 3n) features if ``periodic`` else the states themselves.

    Works for numpy arrays and torch tensors.
    """
    if not periodic:
        return states
    n = states.shape[-1] // 2
    q, v = states[..., :n], states[..., n:]
    if isinstance(states, np.ndarray):
        return np.concatenate([np.cos(q), np.sin(q), v], axis=-1)
    import torch
    return torch.cat([torch.cos(q), torch.sin(q), v], dim=-1)


def feature_dim(num_joints: int, periodic: bool) -> int:
    return 3 * num_joints if periodic else 2 * num_joints
