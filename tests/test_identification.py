"""A tiny training run must identify a synthetic switched law (no Drake involved)."""

import numpy as np
import torch

from sdn_drake.evaluation import best_mode_matching, gain_relative_errors, mode_agreement
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.training import SdnConfig, train_sdn


def test_tiny_sdn_identifies_two_mode_switched_law():
    rng = np.random.default_rng(1)
    family = PidLawFamily(num_joints=1, learned=("kp", "kd", "log_noise"), action_limit=None)
    q = rng.uniform(-1, 1, 1500)
    v = rng.uniform(-1, 1, 1500)
    true_mode = (q > 0).astype(int)                     # switching surface q = 0
    table = np.array([[-3.0, -1.0, np.log(0.02)], [2.0, 0.5, np.log(0.02)]])
    gains = table[true_mode]
    actions = gains[:, 0] * q + gains[:, 1] * v + 0.02 * rng.normal(size=q.shape)
    states = np.stack([q, v], 1)
    model, _ = train_sdn(states, actions[:, None], family,
                         SdnConfig(num_modes=2, epochs=150, batch_size=128), seed=0)
    with torch.no_grad():
        predicted = model.encoder(model.features(torch.as_tensor(states))).argmax(-1).numpy()
    assert mode_agreement(predicted, true_mode, 2, 2) > 0.97
    matching = best_mode_matching(predicted, true_mode, 2, 2)
    errors = gain_relative_errors(family, model.mode_table().numpy(), table, matching)
    assert max(errors.values()) < 0.05
