"""Base class for the sampled hybrid PID controllers (the teachers, the learned SDN, one law)."""

import numpy as np
from pydrake.systems.framework import LeafSystem

from sdn_drake.laws import PidLawFamily


class SampledLawController(LeafSystem):
    """A zero-order-hold controller that picks a mode and applies that mode's PID law.

    Every ``period`` seconds (and at initialisation) it reads the joint state ``[q, v]`` from
    the ``state`` input port, asks :meth:`select_mode` for a mode, evaluates that mode's law of
    the :class:`~sdn_drake.laws.PidLawFamily` and holds the result in discrete state until the next
    sample. Output ports (all held between samples):

    - ``action``: the saturated law output (m: n for a PID family), N·m;
    - ``mode``: the active mode index (1), as a float;
    - ``parameters``: the active law's packed learned parameters (``family.num_learned``).

    When the family has an integral term the last L positions are kept in discrete state too.

    Subclasses implement :meth:`select_mode`; ``mode_parameters`` is the (K, num_learned) table of
    the modes' packed parameters, each row unpacked once here. A subclass whose law parameters
    are not a fixed table (a network that predicts them) overrides :meth:`select_law` instead
    and passes ``table_laws=False``.
    """

    def __init__(self, family: PidLawFamily, mode_parameters, period: float,
                 table_laws: bool = True):
        super().__init__()
        mode_parameters = np.asarray(mode_parameters, dtype=float)
        if mode_parameters.ndim != 2 or mode_parameters.shape[1] != family.num_learned:
            raise ValueError(f"mode_parameters must have shape (K, {family.num_learned}), "
                             f"got {mode_parameters.shape}")
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period}")
        self.family = family
        self.mode_parameters = mode_parameters
        # The unpacked law of every table row, when select_law only ever returns table rows.
        self._table_laws = [family.unpack(row) for row in mode_parameters] if table_laws else None
        self.period = period
        n = family.num_joints
        self._n = n
        self.state_input_port = self.DeclareVectorInputPort("state", 2 * n)
        self._action = self.DeclareDiscreteState(family.num_actions)
        self._mode = self.DeclareDiscreteState(1)
        self._parameters = self.DeclareDiscreteState(family.num_learned)
        self._window = family.integral_window
        if self._window:
            # Past positions, newest first, then how many of them are valid.
            self._history = self.DeclareDiscreteState(self._window * n + 1)
        # The initialisation event makes the outputs valid before the first step; the periodic
        # event also fires at t = 0, and only it advances the integral history.
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.action_output_port = self.DeclareStateOutputPort("action", self._action)
        self.mode_output_port = self.DeclareStateOutputPort("mode", self._mode)
        self.parameters_output_port = self.DeclareStateOutputPort("parameters", self._parameters)

    @property
    def num_modes(self) -> int:
        return len(self.mode_parameters)

    def select_mode(self, context, state: np.ndarray) -> int:
        """The mode to apply at this sample (override)."""
        raise NotImplementedError

    def select_law(self, context, state: np.ndarray) -> tuple[int, np.ndarray]:
        """The mode and the packed parameters of the law to apply at this sample (default: the
        table row of :meth:`select_mode`)."""
        mode = int(self.select_mode(context, state))
        return mode, self.mode_parameters[mode]

    def perturbation(self, context) -> np.ndarray | float:
        """Added to the law output before saturation (default none; a noisy demonstrator
        overrides it)."""
        return 0.0

    def _initialize(self, context, discrete_state):
        self._update(context, discrete_state, advance_history=False)

    def _update(self, context, discrete_state, advance_history=True):
        x = self.state_input_port.Eval(context)
        if not np.isfinite(x).all():
            raise ValueError(f"{type(self).__name__} {self.get_name()!r}: input port 'state' "
                             f"holds NaN or inf: {x}")
        n = self._n
        q, v = x[:n], x[n:]
        mode, packed = self.select_law(context, x)
        law = (self.family.unpack(packed) if self._table_laws is None
               else self._table_laws[mode])
        if self._window:
            history = context.get_discrete_state(self._history).get_value()
            past = history[:-1].reshape(self._window, n)
            count = history[-1]
            mean = self.family.action_mean(law, q, v, past.sum(axis=0), count)
            if advance_history:
                shifted = np.concatenate([q, past[:-1].reshape(-1),
                                          [min(count + 1, self._window)]])
                discrete_state.set_value(self._history, shifted)
        else:
            mean = self.family.action_mean(law, q, v)
        discrete_state.set_value(self._action,
                                 self.family.saturate(mean + self.perturbation(context)))
        discrete_state.set_value(self._mode, [mode])
        discrete_state.set_value(self._parameters, packed)


class FixedLawController(SampledLawController):
    """One PID law applied everywhere, sampled like the hybrid controllers (for checks of a
    single mode in closed loop). ``parameters``: the law's packed learned parameters."""

    def __init__(self, family: PidLawFamily, parameters, period: float):
        super().__init__(family, np.atleast_2d(np.asarray(parameters, dtype=float)), period)

    def select_mode(self, context, state):
        return 0
