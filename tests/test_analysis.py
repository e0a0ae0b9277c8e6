import math

import numpy as np
import pytest

import torch

from sdn_drake.analysis import (check_certificate, check_pendulum_checkpoint, classify,
                                mode_equilibria, region_of_attraction)
from sdn_drake.analysis.stability import linearize_closed_loop
from sdn_drake.checkpoint import CheckpointError
from sdn_drake.diagrams.fixed_mode import pendulum_mode_loop, pendulum_parameters
from sdn_drake.features import StateEncoderSpec
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.io import save_model
from sdn_drake.models.networks import SwitchingDensityNetwork
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.policy import Policy


@pytest.mark.parametrize("k_theta,k_omega", [(-10.0, -2.0), (-6.0, -0.5), (4.0, 1.0), (0.0, 2.0)])
def test_linearisation_matches_closed_form(k_theta, k_omega):
    configure = pendulum_parameters(GYM_PENDULUM)
    # about upright (branch reference pi): Jacobian [[0, 1], [15 + 3 k_theta, 3 k_omega]]
    upright = pendulum_mode_loop(k_theta, k_omega, math.pi, None)
    a = linearize_closed_loop(upright, configure, [math.pi, 0.0])
    expected = np.array([[0.0, 1.0], [15.0 + 3 * k_theta, 3 * k_omega]])
    np.testing.assert_allclose(a, expected, atol=1e-8)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(a)),
                               np.sort_complex(np.linalg.eigvals(expected)), atol=1e-8)
    # about hanging the sign of the 15 flips (law error measured from the hanging state)
    hanging = pendulum_mode_loop(k_theta, k_omega, 0.0, None)
    a = linearize_closed_loop(hanging, configure, [0.0, 0.0])
    np.testing.assert_allclose(a, [[0.0, 1.0], [-15.0 + 3 * k_theta, 3 * k_omega]], atol=1e-8)


def test_unstable_law_is_classified_unstable():
    # positive position feedback at upright
    equilibria = mode_equilibria(3.0, 0.0)
    upright = [e for e in equilibria if e["name"] == "upright"]
    assert upright and upright[0]["verdict"] == "unstable" and not upright[0]["stable"]
    assert classify([-1.0, 0.5]) == "unstable"
    assert classify([-1.0 + 2j, -1.0 - 2j]) == "asymptotically stable"
    assert classify([2j, -2j]) == "marginal"


def _pendulum_sdn_checkpoint(path, table):
    family = GYM_PENDULUM.law_family()
    model = SwitchingDensityNetwork(StateEncoderSpec(), family, num_modes=len(table))
    with torch.no_grad():
        model.mode_parameters.weight.copy_(torch.as_tensor(np.asarray(table, float)).T)
    save_model(model, path)
    return Policy(path)


def test_stabilising_law_is_certified_and_its_boundary_converges(tmp_path):
    policy = _pendulum_sdn_checkpoint(tmp_path / "b.npz", [[-10.0, -2.0, math.log(0.05)]])
    equilibria = mode_equilibria(-10.0, -2.0)
    upright = next(e for e in equilibria if e["name"] == "upright")
    assert upright["stable"]
    np.testing.assert_allclose(upright["state"], [math.pi, 0.0], atol=1e-6)
    cert = region_of_attraction(-10.0, -2.0, upright["state"], math.pi)
    assert 0 < cert.level <= 1
    # the certified set never leaves the unsaturated slab
    boundary = cert.boundary(64)
    u = -10.0 * (boundary[:, 0] - math.pi) - 2.0 * boundary[:, 1]
    assert np.all(np.abs(u) <= 2.0 + 1e-6)
    check = check_certificate(policy.family, policy.mode_table[0], cert, math.pi, samples=16,
                              duration=8.0)
    assert check["converged_continuous"] == 1.0
    assert check["converged_sampled_20hz"] == 1.0


def test_unsupported_checkpoint_gets_clear_error(tmp_path):
    family = PidLawFamily(num_joints=2, learned=("reference",), fixed={"kp": (-1.0, -1.0)})
    model = SwitchingDensityNetwork(StateEncoderSpec(), family, num_modes=2)
    save_model(model, tmp_path / "arm.npz")
    with pytest.raises(CheckpointError, match="2 joints"):
        check_pendulum_checkpoint(Policy(tmp_path / "arm.npz"))
