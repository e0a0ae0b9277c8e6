"""Any Drake controller system, run as a sampled controller with the ports of the learned ones."""

from typing import Callable

import numpy as np
from pydrake.systems.framework import LeafSystem


class SampledSystemController(LeafSystem):
    """Samples a Drake controller system (one state input, one action output, direct
    feedthrough: Drake's ``AcrobotSpongController``, say) every ``period`` seconds and holds
    its action, as a digital controller would run it.

    Ports: ``state`` in; ``action`` and ``mode`` out (held between samples), as
    :class:`~sdn_drake.systems.sampled_law_controller.SampledLawController`'s, so that the
    recorders and closed loops take it in place of a learned controller. The mode is
    ``mode_function(state)`` (a module-level function of one state [q, v]; evaluation only,
    e.g. the branch a hybrid controller's own rule picks) or 0.

    Args:
        system: the controller (its input port 0 reads the state, output port 0 is the
            action); it is evaluated in a context of its own, not added to the diagram.
        period: the sample period (s).
        mode_function: the state's mode, or None.
    """

    def __init__(self, system, period: float, mode_function: Callable | None = None):
        super().__init__()
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period}")
        self.system = system
        self.period = float(period)
        self.mode_function = mode_function
        self._context = system.CreateDefaultContext()
        self._input = system.get_input_port(0)
        self._output = system.get_output_port(0)
        size = self._input.size()
        self.state_input_port = self.DeclareVectorInputPort("state", size)
        self._action = self.DeclareDiscreteState(self._output.size())
        self._mode = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.action_output_port = self.DeclareStateOutputPort("action", self._action)
        self.mode_output_port = self.DeclareStateOutputPort("mode", self._mode)

    def _update(self, context, discrete_state):
        x = np.asarray(self.state_input_port.Eval(context), dtype=float)
        if not np.isfinite(x).all():
            raise ValueError(f"{type(self).__name__} {self.get_name()!r}: input port 'state' "
                             f"holds NaN or inf: {x}")
        self._input.FixValue(self._context, x)
        discrete_state.set_value(self._action, self._output.Eval(self._context))
        mode = 0 if self.mode_function is None else int(self.mode_function(x))
        discrete_state.set_value(self._mode, [mode])
