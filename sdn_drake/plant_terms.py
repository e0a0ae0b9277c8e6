"""The terms of underactuated control, computed from a plant's model file with Drake.

For a MultibodyPlant ``M(q) v' + h(q, v) = B u`` (``h``: Coriolis and centrifugal terms, minus
gravity, plus joint damping; ``B``: the actuation matrix, n x m), with ``P`` the rows of the m
actuated joints:

- **collocated partial feedback linearisation** (PFL): the torque that gives the actuated
  joints the acceleration ``y`` is ``u = A^-1 y + A^-1 P M^-1 h`` with ``A = P M^-1 B`` (m x m).
  :meth:`PlantTerms.pfl` returns ``A^-1`` (N·m per rad/s^2; N per m/s^2 on a prismatic joint)
  and the bias torque ``A^-1 P M^-1 h`` (N·m). For Drake's acrobot (elbow actuated) with
  ``M^-1 = [[a1, a2], [a2, a3]]`` and ``h = [C0, C1]``, that is ``1 / a3`` and
  ``a2 C0 / a3 + C1``: the swing-up of ``AcrobotSpongController``.
- **energy**: the plant's total energy ``E = KE + PE`` (J), as ``EvalKineticEnergy`` and
  ``EvalPotentialEnergy`` give it, and the energy of the unactuated joints' motion: ``E`` with
  the actuated joints' velocities set to zero (a cart-pole's pole energy in the cart's frame).

Every term is evaluated for any scalar type: ``float`` (training features, the sampled
controllers), ``AutoDiffXd`` (``Linearize``, equilibria) and ``Expression`` (the symbolic form
with the mode held). ``h`` is assembled from ``CalcBiasTerm``, ``CalcGravityGeneralizedForces``
and the joints' damping; :class:`PlantTerms` checks once, against Drake's forward dynamics, that
these are all the forces the model holds (a spring or another force element is refused rather
than left out).
"""

import numpy as np

from sdn_drake.model_files import PlantModelError, continuous_plant

_CHECK_TOLERANCE = 1e-8
"""Relative agreement of h with Drake's forward dynamics that :class:`PlantTerms` requires."""


def _inverse(matrix):
    """The inverse of a small square matrix of floats, AutoDiffXd or Expression."""
    matrix = np.asarray(matrix)
    if matrix.dtype != object:
        return np.linalg.inv(matrix)
    if matrix.shape == (1, 1):
        return np.array([[1.0 / matrix[0, 0]]], dtype=object)
    import pydrake.symbolic as symbolic
    if isinstance(matrix.flat[0], symbolic.Expression):
        return symbolic.inv(matrix)
    # AutoDiffXd: Gauss-Jordan elimination (the matrices are small and positive definite, so
    # no pivoting is needed).
    size = len(matrix)
    work = np.hstack([matrix.copy(), np.eye(size, dtype=float).astype(object)])
    for i in range(size):
        work[i] = work[i] / work[i, i]
        for j in range(size):
            if j != i:
                work[j] = work[j] - work[j, i] * work[i]
    return work[:, size:]


class PlantTerms:
    """The PFL and energy terms of one plant model (see the module docstring).

    Args:
        model: the plant's model file (path or ``package://`` URL).
        actuated_joints: the joints (indices into q) the m actuators drive, in the plant's
            actuator order; checked against the model's actuation matrix.
        energy_reference: the state [q, v] at which the energy target is taken (E - E(x_ref)).
    Raises:
        PlantModelError: the model does not parse, its state is not [q, v] with one velocity
            per position, its actuators are not those joints, or it holds forces beyond gravity
            and joint damping.
    """

    def __init__(self, model, actuated_joints, energy_reference):
        plant = continuous_plant(model)
        self.model = str(model)
        nq, nv, nu = plant.num_positions(), plant.num_velocities(), plant.num_actuators()
        if nq != nv:
            raise PlantModelError(f"{model}: {nq} positions and {nv} velocities; the law's "
                                  "terms need one velocity per position (no floating base)")
        b = plant.MakeActuationMatrix()
        driven = [int(np.flatnonzero(b[:, a])[0]) if np.count_nonzero(b[:, a]) == 1 else None
                  for a in range(nu)]
        if None in driven or list(actuated_joints) != driven:
            raise PlantModelError(f"{model}: its {nu} actuator(s) drive joints {driven} (the "
                                  f"actuation matrix B), the law family says "
                                  f"{list(actuated_joints)}; set actuated_joints to {driven}")
        self.num_joints, self.num_actions = nq, nu
        self.actuation_matrix = b
        self.actuated = np.asarray(driven, dtype=int)
        self.damping = np.zeros(nv)
        from pydrake.multibody.tree import JointIndex
        for index in range(plant.num_joints()):
            joint = plant.get_joint(JointIndex(index))
            if joint.num_velocities():
                start = joint.velocity_start()
                self.damping[start:start + joint.num_velocities()] = \
                    joint.default_damping_vector()
        self._plants = {float: self._with_context(plant)}
        self._check_forces(plant)
        x_ref = np.asarray(energy_reference, dtype=float)
        self.reference_energy = self.energy(x_ref)
        self.reference_energy_unactuated = self.energy(x_ref, unactuated=True)

    @staticmethod
    def _with_context(plant):
        context = plant.CreateDefaultContext()
        return plant, context

    def _plant(self, scalar):
        """(plant, context) of the scalar type ``scalar`` (float, AutoDiffXd, Expression)."""
        if scalar not in self._plants:
            plant = self._plants[float][0]
            converted = plant.ToAutoDiffXd() if scalar.__name__ == "AutoDiffXd" \
                else plant.ToSymbolic()
            self._plants[scalar] = self._with_context(converted)
        return self._plants[scalar]

    def _context(self, x):
        x = np.asarray(x)
        scalar = float if x.dtype != object else type(x.flat[0])
        plant, context = self._plant(scalar)
        plant.SetPositionsAndVelocities(context, x)
        return plant, context

    def _check_forces(self, plant):
        """PlantModelError unless ``h`` equals -M v' of Drake's forward dynamics with u = 0 at a
        few states (some force element would be missing from the terms otherwise)."""
        context = plant.CreateDefaultContext()
        plant.get_actuation_input_port().FixValue(context, np.zeros(self.num_actions))
        rng = np.random.default_rng(0)
        for _ in range(3):
            x = rng.uniform(-2.0, 2.0, 2 * self.num_joints)
            plant.SetPositionsAndVelocities(context, x)
            forward = -plant.CalcMassMatrix(context) @ \
                plant.EvalTimeDerivatives(context).CopyToVector()[self.num_joints:]
            mass, bias = self.dynamics(x)
            if np.abs(bias - forward).max() > _CHECK_TOLERANCE * (1 + np.abs(forward).max()):
                raise PlantModelError(f"{self.model}: the plant holds forces beyond gravity and "
                                      "joint damping (a spring or another force element), "
                                      "which the law's terms do not model")

    def dynamics(self, x):
        """(M (n x n), h (n)) at the state ``x`` [q, v] (SI units)."""
        plant, context = self._context(x)
        v = np.asarray(x)[self.num_joints:]
        mass = plant.CalcMassMatrix(context)
        bias = (plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
                + self.damping * v)
        return mass, bias

    def pfl(self, x):
        """(A^-1 (m x m), A^-1 P M^-1 h (m)) at ``x``: the collocated PFL torque is
        ``A^-1 y + bias`` for desired actuated accelerations ``y``."""
        mass, bias = self.dynamics(x)
        inverse = _inverse(mass)
        a = inverse[self.actuated] @ self.actuation_matrix
        gain = _inverse(a)
        return gain, gain @ (inverse[self.actuated] @ bias)

    def energy(self, x, unactuated: bool = False):
        """E(x) = KE + PE (J); ``unactuated``: with the actuated joints' velocities zeroed."""
        x = np.array(x, dtype=object if np.asarray(x).dtype == object else float)
        if unactuated:
            x[self.num_joints + self.actuated] = 0.0 * x[self.num_joints + self.actuated]
        plant, context = self._context(x)
        return plant.EvalKineticEnergy(context) + plant.EvalPotentialEnergy(context)


def joint_units(model) -> list[str]:
    """Per joint of ``model``, "rad" (revolute, continuous) or "m" (prismatic)."""
    plant = continuous_plant(model)
    from pydrake.multibody.tree import JointIndex
    units = ["rad"] * plant.num_positions()
    for index in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(index))
        if joint.num_positions() == 1 and "prismatic" in joint.type_name():
            units[joint.position_start()] = "m"
    return units

