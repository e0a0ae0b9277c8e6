"""identify on the controllers people bring: every family gets a label-free start that the
report names (no silent random start), gains and setpoints learned together, underactuated
action columns, constant columns refused, doubts reported."""

import json
import math

import numpy as np
import pytest
import torch

import sdn_drake
from sdn_drake import Demonstrations
from sdn_drake.testing import systems as testing_systems
from sdn_drake.demonstrations import DemonstrationError
from sdn_drake.laws import PidLawFamily
from sdn_drake.linear_laws import LinearLawFamily
from sdn_drake.models.initialisation import (LawSamples, StartError, applicable_strategy,
                                             initial_mode_parameters)
from sdn_drake.models.training import SdnConfig, TrainingData, train_sdn
from sdn_drake.features import StateEncoderSpec
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.identify import IdentifyConfig, action_columns, identify_sdn_config


def _setpoint_demos(seed=0, samples=3000):
    """One joint, two PD laws with different gains at different setpoints (mode by the sign
    of q), no plant: u = kp (q - r) + kd v + noise."""
    rng = np.random.default_rng(seed)
    q, v = rng.uniform(-2, 2, samples), rng.uniform(-2, 2, samples)
    mode = (q > 0).astype(int)
    kp, kd, r = np.array([-3.0, -8.0]), np.array([-1.0, -2.0]), np.array([-1.2, 0.9])
    u = kp[mode] * (q - r[mode]) + kd[mode] * v + 0.05 * rng.normal(size=samples)
    demos = Demonstrations.from_arrays(np.c_[q, v], u, 0.05,
                                       np.repeat(np.arange(samples // 50), 50),
                                       teacher_mode=mode)
    return demos, np.c_[kp, kd, r]


def test_every_family_resolves_to_a_label_free_start_and_random_only_when_asked():
    assert applicable_strategy(PidLawFamily(learned=["kp", "kd"]), "auto") == "local_fit"
    assert applicable_strategy(PidLawFamily(learned=["kp", "kd", "reference", "log_noise"]),
                               "auto") == "local_affine"
    assert applicable_strategy(PidLawFamily(learned=["kd", "reference"],
                                            fixed={"kp": [-2.0]}), "auto") == "local_affine"
    assert applicable_strategy(PidLawFamily(learned=["reference"], fixed={"kp": [-2.0]}),
                               "auto") == "implied_goals"
    assert applicable_strategy(PidLawFamily(learned=["log_noise"]), "auto") == "fixed_laws"
    assert applicable_strategy(LinearLawFamily(), "auto") == "local_fit"
    assert applicable_strategy(PidLawFamily(), "random") == "random"
    with pytest.raises(StartError, match="kp fixed at 0"):
        applicable_strategy(PidLawFamily(learned=["reference"]), "auto")
    with pytest.raises(ValueError, match="init 'local_affine' needs"):
        applicable_strategy(PidLawFamily(learned=["kp"]), "local_affine")


def test_gains_and_setpoints_start_from_local_affine_fits():
    """The start alone (no training) is within a few percent of both laws."""
    demos, truth = _setpoint_demos()
    family = PidLawFamily(num_joints=1, learned=["kp", "kd", "reference", "log_noise"])
    data = TrainingData(demos, family, StateEncoderSpec())
    start = initial_mode_parameters(LawSamples(family, data.states, data.actions), 2,
                                    SdnConfig(num_modes=2), torch.Generator().manual_seed(0))
    start = start.numpy()[np.argsort(start.numpy()[:, 0])[::-1]]     # kp -3 first
    np.testing.assert_allclose(start[:, :3], truth, rtol=0.05, atol=0.02)


def test_the_local_fit_that_cannot_fit_k_laws_raises_instead_of_falling_back():
    demos, _ = _setpoint_demos(samples=600)
    saturated = Demonstrations.from_arrays(demos.states, np.clip(demos.actions, -0.01, 0.01),
                                           0.05, demos.episode)
    family = PidLawFamily(num_joints=1, learned=["kp", "kd", "log_noise"], action_limit=0.01)
    with pytest.raises(StartError, match="fitted a law around only"):
        train_sdn(saturated, family, config=SdnConfig(num_modes=2, epochs=1), seed=0)


def test_identify_names_the_start_and_recovers_gains_with_setpoints(tmp_path):
    demos, truth = _setpoint_demos()
    family = PidLawFamily(num_joints=1, learned=["kp", "kd", "reference", "log_noise"])
    config = IdentifyConfig(restarts=2, sdn=identify_sdn_config(epochs=60),
                            execution=ExecutionConfig(workers=1))
    result = sdn_drake.identify(demos, family, modes=2, out=tmp_path / "out", config=config)
    assert result.start["strategy"] == "local_affine"
    assert all(r.start == "local_affine" for r in result.restarts)
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["start"]["strategy"] == "local_affine"
    report = (tmp_path / "out" / "report.md").read_text()
    assert "Start of the laws: **local_affine**" in report
    learned = sorted([[law.kp[0], law.kd[0], law.reference[0]] for law in result.laws],
                     reverse=True)
    np.testing.assert_allclose(learned, truth, rtol=0.02, atol=0.01)
    assert result.mode_agreement > 0.98


def test_unactuated_action_columns_are_left_out_when_zero_and_refused_otherwise():
    family = LinearLawFamily(num_joints=2, actuated_joints=[1], features=["e0", "e1"])
    rng = np.random.default_rng(0)
    states = rng.normal(size=(100, 4))
    actions = np.c_[np.zeros(100), rng.normal(size=100)]
    demos = Demonstrations.from_arrays(states, actions, 0.05)
    kept, notes = action_columns(demos, family)
    assert kept.actions.shape == (100, 1) and np.array_equal(kept.actions[:, 0], actions[:, 1])
    assert "u0" in notes[0] and "left out" in notes[0]
    moving = Demonstrations.from_arrays(states, np.c_[np.full(100, 0.1), actions[:, 1]], 0.05)
    with pytest.raises(DemonstrationError, match="u0 are of joints the law family does not "
                                                 "actuate"):
        action_columns(moving, family)


def test_a_constant_action_column_is_refused_before_fitting(tmp_path):
    rng = np.random.default_rng(0)
    states = rng.normal(size=(200, 4))
    demos = Demonstrations.from_arrays(states, np.c_[rng.normal(size=200), np.zeros(200)],
                                       0.05, np.repeat(np.arange(4), 50))
    with pytest.raises(DemonstrationError, match="action column 1 is 0 in every sample"):
        sdn_drake.identify(demos, PidLawFamily(num_joints=2), modes=1, out=tmp_path / "o",
                           config=IdentifyConfig.quick())
    assert not (tmp_path / "o").exists()


def test_doubts_name_an_undetermined_gain_and_print_one_line_each(tmp_path, capsys):
    """A velocity column that never varies: the kd learned on it is flagged, in the report,
    metrics.json and on stderr."""
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, 400)
    demos = Demonstrations.from_arrays(np.c_[q, np.zeros(400)], -2 * q
                                       + 0.05 * rng.normal(size=400), 0.05,
                                       np.repeat(np.arange(8), 50))
    config = IdentifyConfig.quick(restarts=1, execution=ExecutionConfig(workers=1))
    result = sdn_drake.identify(demos, PidLawFamily(num_joints=1), modes=1,
                                out=tmp_path / "out", config=config, verbose=True)
    kinds = [d.kind for d in result.doubts]
    assert "undetermined" in kinds
    message = next(d.message for d in result.doubts if d.kind == "undetermined")
    assert "kd[0]" in message
    err = capsys.readouterr().err
    assert err.count("warning: doubtful identification (undetermined)") == 1
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["doubts"][0]["kind"] == "undetermined"
    assert "kd[0]" in (tmp_path / "out" / "report.md").read_text()


def test_a_well_posed_identification_reports_no_doubt(tmp_path):
    demos, _ = _setpoint_demos()
    family = PidLawFamily(num_joints=1, learned=["kp", "kd", "reference", "log_noise"])
    config = IdentifyConfig(restarts=2, sdn=identify_sdn_config(epochs=60),
                            execution=ExecutionConfig(workers=1))
    result = sdn_drake.identify(demos, family, modes=2, out=tmp_path / "out", config=config)
    assert result.doubts == []
    assert "None found" in (tmp_path / "out" / "report.md").read_text()


@pytest.mark.slow
def test_identify_recovers_drakes_acrobot_controller(tmp_path):
    """Drake's AcrobotSpongController, 4,000 samples, K = 2 given, short fits: the swing-up's
    k_e, k_p, k_d and the LQR gain within 1 %, the branch agreement above 95 %, the plant
    analysed with the balance mode stable at upright and a certified region."""
    system = testing_systems.acrobot_spong()
    demos = testing_systems.demonstrations(system, 4000, seed=0)
    config = IdentifyConfig(restarts=1, sdn=identify_sdn_config(epochs=60),
                            execution=ExecutionConfig(workers=1))
    result = sdn_drake.identify(demos, system.family, modes=2, out=tmp_path / "out",
                                plant=system.model, config=config)
    errors = testing_systems.law_errors(system, result.policy,
                                        result.policy.mode(demos.states), demos.teacher_mode)
    assert errors["gain_rel_error"] < 0.01
    assert result.mode_agreement > 0.95
    balance = errors["weights"]["1"]["learned_mode"]
    row = result.stability["modes"][balance]
    assert row["verdict"] == "asymptotically stable"
    np.testing.assert_allclose(row["equilibrium"], [math.pi, 0, 0, 0], atol=1e-3)
    assert row["region_of_attraction"]["certified"]
    assert row["region_of_attraction"]["boundary_converged"] == \
        row["region_of_attraction"]["boundary_checks"]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "pfl:q1" in report and "energy*v1" in report and "boundary states converge" in report
    # sdn-drake analyse --plant gives the same analysis for the checkpoint alone
    from sdn_drake.cli import main
    assert main(["analyse", str(tmp_path / "out" / "sdn.npz"), "--plant", system.model,
                 "--out", str(tmp_path / "analysis"), "--no-progress"]) == 0
    again = json.loads((tmp_path / "analysis" / "stability.json").read_text())
    assert [m["verdict"] for m in again["modes"]] == \
        [m["verdict"] for m in result.stability["modes"]]
    assert again["modes"][balance]["region_of_attraction"]["level"] == \
        row["region_of_attraction"]["level"]
    assert "boundary states converge" in (tmp_path / "analysis" / "stability.md").read_text()


def test_the_command_prints_each_k_of_the_search_without_progress_bars(tmp_path, capsys):
    """--no-progress hides the bars, never the K search's lines (one per K, on stderr)."""
    from sdn_drake.cli import main
    demos, _ = _setpoint_demos(samples=1000)
    demos.save(tmp_path / "demos.npz")
    (tmp_path / "family.yaml").write_text("num_joints: 1\nlearned: [kp, kd, reference, "
                                          "log_noise]\ndt: 0.05\n")
    code = main(["identify", str(tmp_path / "demos.npz"), "--family",
                 str(tmp_path / "family.yaml"), "--quick", "--workers", "1", "--no-progress",
                 "--out", str(tmp_path / "out")])
    assert code == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("K = ")]
    curve = json.loads((tmp_path / "out" / "metrics.json").read_text())["selection"]["curve"]
    assert [int(line.split()[2].rstrip(":")) for line in lines] == \
        [point["num_modes"] for point in curve]


LIMITED_JOINT_URDF = """<?xml version="1.0"?>
<robot name="limited">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0 0 -0.5"/><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="base_weld" type="fixed"><parent link="world"/><child link="base"/></joint>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 1 0"/><limit lower="-1.0" upper="1.0" effort="10" velocity="10"/></joint>
  <transmission type="SimpleTransmission" name="t">
    <actuator name="motor"/><joint name="shoulder"/><mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
"""


def test_a_reference_outside_the_joint_limits_is_one_line(tmp_path, capsys):
    from sdn_drake.cli import main
    demos, _ = _setpoint_demos(samples=400)
    demos.save(tmp_path / "demos.npz")
    (tmp_path / "robot.urdf").write_text(LIMITED_JOINT_URDF)
    (tmp_path / "family.yaml").write_text("num_joints: 1\nlearned: [kp, kd]\n"
                                          "fixed: {reference: [2.0]}\ndt: 0.05\n")
    code = main(["identify", str(tmp_path / "demos.npz"), "--family",
                 str(tmp_path / "family.yaml"), "--plant", str(tmp_path / "robot.urdf"),
                 "--modes", "1", "--quick", "--workers", "1", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert "reference for joint 0 (2) is outside the joint's position limits [-1, 1]" in err
    assert not (tmp_path / "out").exists()
