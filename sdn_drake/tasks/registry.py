"""The paper's experiments as ``sdn-drake`` runs them: a command name -> its task.

The command line builds one subcommand per entry (with the shared pipeline options) and runs
it through :meth:`PipelineTask.load`; nothing here imports a task until it runs, so that
``sdn-drake --help`` stays fast. A new pipeline is one entry here and one task module with a
checked config class, a ``run_*(out, config, progress=, force=, inputs=)`` function and a
``summary_line(result)``.
"""

import importlib
from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class PipelineTask:
    """One shipped experiment: its help line, its ``--seeds`` help (the default number of SDN
    restarts), and the module, config class and run function that make it."""

    help: str
    restarts: str
    module: str
    config: str
    run: str

    def load(self) -> tuple[type, Callable, Callable]:
        """(config class, run function, ``summary_line``) of the task's module."""
        module = importlib.import_module(self.module)
        return getattr(module, self.config), getattr(module, self.run), module.summary_line


PIPELINES = {
    "pendulum": PipelineTask(
        "record, identify and evaluate the pendulum teacher (make demo)",
        "default 10; 2 with --quick", "sdn_drake.tasks.pendulum", "PendulumPipelineConfig",
        "run_pendulum_pipeline"),
    "inspection": PipelineTask(
        "identify the inspection tour's goals from camera images",
        "default 4; 1 with --quick", "sdn_drake.tasks.inspection", "InspectionPipelineConfig",
        "run_inspection_pipeline"),
    "suitcase": PipelineTask(
        "identify the suitcase opening's two PD laws from camera images and open the lid "
        "from images", "default 5; 1 with --quick", "sdn_drake.tasks.suitcase",
        "SuitcasePipelineConfig", "run_suitcase_pipeline"),
}
