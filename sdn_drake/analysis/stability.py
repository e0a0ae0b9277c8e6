"""Generic closed-loop stability tools on Drake diagrams: equilibria, linearisation, verdicts.

They work on any closed-loop Diagram with continuous state and no input ports whose systems all
support AutoDiff scalar conversion (Drake's primitives and plants do; Python LeafSystems do not,
which is why the analysis builds its loops from primitives).
"""

from typing import Callable

import numpy as np
from pydrake.solvers import MathematicalProgram, Solve
from pydrake.systems.primitives import Linearize

STABILITY_TOLERANCE = 1e-9


def rk4_step(derivative: Callable, x, v, dt: float):
    """One classical Runge-Kutta step of dt (s) for (x', v') = ``derivative(x, v)`` (a
    second-order system as position and speed, arrays evaluated elementwise); returns the new
    (x, v). The simulation-based checks of the pendulum certificates integrate with it."""
    k1 = derivative(x, v)
    k2 = derivative(x + dt / 2 * k1[0], v + dt / 2 * k1[1])
    k3 = derivative(x + dt / 2 * k2[0], v + dt / 2 * k2[1])
    k4 = derivative(x + dt * k3[0], v + dt * k3[1])
    return (x + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))


def find_equilibrium(diagram, configure_context: Callable, guess, lower, upper):
    """A state x* with zero time derivatives near ``guess``, within [lower, upper].

    Solved with Drake's MathematicalProgram: minimise |x - guess|^2 subject to f(x) = 0, with
    f evaluated by the AutoDiff-converted diagram. ``configure_context(diagram, context)`` sets
    parameters on a fresh context of either scalar type. Returns x* or None when infeasible.
    """
    diagram_ad = diagram.ToAutoDiffXd()
    context_ad = diagram_ad.CreateDefaultContext()
    configure_context(diagram_ad, context_ad)
    guess = np.asarray(guess, dtype=float)
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(len(guess), "x")

    def derivatives(xv):
        context_ad.SetContinuousState(xv)
        return diagram_ad.EvalTimeDerivatives(context_ad).CopyToVector()

    prog.AddConstraint(derivatives, lb=np.zeros(len(guess)), ub=np.zeros(len(guess)), vars=x)
    prog.AddBoundingBoxConstraint(lower, upper, x)
    prog.AddQuadraticErrorCost(np.eye(len(guess)), guess, x)
    result = Solve(prog, guess)
    if not result.is_success():
        return None
    solution = result.GetSolution(x)
    context = diagram.CreateDefaultContext()
    configure_context(diagram, context)
    context.SetContinuousState(solution)
    residual = diagram.EvalTimeDerivatives(context).CopyToVector()
    return solution if np.max(np.abs(residual)) < 1e-6 else None


def linearize_closed_loop(diagram, configure_context: Callable, state) -> np.ndarray:
    """The state matrix A of Drake's ``Linearize`` of ``diagram`` at ``state``."""
    context = diagram.CreateDefaultContext()
    configure_context(diagram, context)
    context.SetContinuousState(np.asarray(state, dtype=float))
    linear = Linearize(diagram, context, equilibrium_check_tolerance=1e-6)
    return linear.A()


def classify(eigenvalues) -> str:
    """'asymptotically stable', 'unstable' or 'marginal' from continuous-time eigenvalues."""
    real = np.real(eigenvalues)
    if np.all(real < -STABILITY_TOLERANCE):
        return "asymptotically stable"
    if np.any(real > STABILITY_TOLERANCE):
        return "unstable"
    return "marginal"
