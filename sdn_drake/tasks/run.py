"""The skeleton every command's run shares: :class:`Run` and the one training job.

A run writes one output folder atomically (:func:`sdn_drake.files.atomic_output_dir`: the folder
is checked, writable and with free space, before any work, and replaces the previous output only
when the run succeeds), times its stages (``with run.stage("training"):`` adds the seconds to
``run.timings["training_s"]``), runs its jobs as the config's
:class:`~sdn_drake.tasks.execution.ExecutionConfig` says, keeps the chosen restart as
``sdn.npz``, and finishes with metrics.json, report.md and, where the task has figures,
animations or replays, report.html. The tasks hold what they compute; this module holds how a
run goes.
"""

import contextlib
import shutil
import time
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Callable

from sdn_drake.config import config_from_dict
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.files import atomic_output_dir, write_json, write_text
from sdn_drake.laws import PidLawFamily
from sdn_drake.tasks.common import train_and_save
from sdn_drake.tasks.execution import ExecutionConfig, run_jobs, worker_pool
from sdn_drake.viz import write_html_report


class Run:
    """One command's run into the output folder ``out`` (a context manager; inside it
    ``run.work`` is the folder being written).

    ``execution``: where the jobs run; ``progress``: whether stages show progress bars;
    ``force`` and ``inputs`` (the files the command read, which the folder may not hold): as
    :func:`~sdn_drake.files.atomic_output_dir` takes them; ``pool``: keep one worker pool for
    the whole run rather than one per stage (for runs of many short stages).
    """

    def __init__(self, out, execution: ExecutionConfig | None = None, progress: bool = True,
                 force: bool = False, inputs=(), pool: bool = False):
        self.out = Path(out)
        self.execution = ExecutionConfig() if execution is None else execution
        self.progress = progress
        self.timings: dict[str, float] = {}
        self._force, self._inputs, self._pool = force, list(inputs), pool
        self._stack = contextlib.ExitStack()
        self.work: Path | None = None

    def __enter__(self) -> "Run":
        self._started = time.perf_counter()
        with self._stack as stack:
            self.work = stack.enter_context(atomic_output_dir(self.out, self._inputs,
                                                              self._force))
            if self._pool:
                stack.enter_context(worker_pool(self.execution))
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc_info):
        return self._stack.__exit__(*exc_info)

    @contextlib.contextmanager
    def stage(self, name: str):
        """Times the block: adds its seconds to ``timings[name + "_s"]`` (a stage that runs
        more than once, such as training after corrections, adds up)."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            key = f"{name}_s"
            self.timings[key] = self.timings.get(key, 0.0) + time.perf_counter() - t0

    def label(self, text: str) -> str | None:
        """``text`` as a progress bar's label, or None when this run shows no progress."""
        return text if self.progress else None

    def jobs(self, function: Callable, jobs, label: str, unit: str = "job"):
        """:func:`~sdn_drake.tasks.execution.run_jobs` as this run's execution says, with a
        progress bar labelled ``label``."""
        return run_jobs(function, jobs, self.execution, self.label(label), unit=unit)

    def train(self, job: "TrainingJob", config, data_path: Path, restarts=("sdn",),
              baselines=(), num_restarts: int | None = None) -> dict:
        """Trains, as jobs, ``num_restarts`` (default ``config.num_seeds``) restarts of every
        model of ``restarts`` (seeds ``config.seed``, ``config.seed + 1``, ..., saved as
        ``checkpoints/<kind>_seed<seed>.npz``) and one of every model of ``baselines`` (seed
        ``config.seed``, ``checkpoints/<kind>.npz``); returns the histories by (kind, seed)."""
        checkpoints = self.work / "checkpoints"
        checkpoints.mkdir(exist_ok=True)
        count = config.num_seeds if num_restarts is None else num_restarts
        def restarts_of(kinds):
            return [(kind, config.seed + i, f"{kind}_seed{config.seed + i}.npz")
                    for kind in kinds for i in range(count)]
        # The first model's restarts, the baselines, then the other models' restarts.
        plan = (restarts_of(restarts[:1]) + [(kind, config.seed, f"{kind}.npz")
                                             for kind in baselines]
                + restarts_of(restarts[1:]))
        histories = {}
        with self.stage("training"):
            for kind, seed, history in self.jobs(
                    job, [(kind, str(data_path), seed, config, str(checkpoints / name))
                          for kind, seed, name in plan], "training", unit="model"):
                histories[(kind, seed)] = history
        return histories

    def keep(self, checkpoint: str, as_name: str = "sdn.npz") -> Path:
        """Copies ``checkpoints/<checkpoint>`` to ``as_name`` in the folder (the chosen
        restart); returns the copy's path."""
        kept = self.work / as_name
        shutil.copy(self.work / "checkpoints" / checkpoint, kept)
        return kept

    def finish(self, result, report: Callable[[], str], figures=(), animations=(), replays=()):
        """Records ``timings["total_s"]``, then writes metrics.json (``result``: a dict, or a
        dataclass whose ``timings`` is this run's, written by its ``to_dict()`` where it has
        one, else ``asdict``), report.md (``report()``'s text, rendered after the total is
        recorded, so that the report's times include it) and, where any figure, animation or
        replay is given (each a (file, caption) pair), report.html."""
        self.timings["total_s"] = time.perf_counter() - self._started
        metrics = result.to_dict() if hasattr(result, "to_dict") else result
        write_json(self.work / "metrics.json", asdict(metrics) if is_dataclass(metrics)
                   else metrics)
        write_text(self.work / "report.md", report())
        if figures or animations or replays:
            write_html_report(self.work, figures=list(figures), animations=list(animations),
                              replays=list(replays))


@dataclass(frozen=True)
class TrainingJob:
    """Trains one model on saved demonstrations and saves its checkpoint: the job of
    :meth:`Run.train` (picklable, so that it runs in worker processes and on Ray).

    ``family``: every mode's law family, or None for the one in the demonstrations'
    ``metadata["family"]``; ``frames``: a module-level function ``(demonstrations, config) ->
    demonstrations`` that picks the training frames (None: all of them); ``models``: the
    report's name of a model -> the model trained (:func:`~sdn_drake.tasks.common.
    train_and_save`'s), where they differ.
    """

    family: PidLawFamily | None = None
    frames: Callable | None = None
    models: tuple[tuple[str, str], ...] = ()

    def __call__(self, kind: str, data_path: str, seed: int, config, out_path: str):
        demos = Demonstrations.load(data_path)
        family = self.family
        if family is None:
            family = config_from_dict(PidLawFamily, demos.metadata.get("family"),
                                      f"{data_path}: metadata.family")
        if self.frames is not None:
            demos = self.frames(demos, config)
        history = train_and_save(dict(self.models).get(kind, kind), demos, family, config,
                                 seed, out_path)
        return kind, seed, history


def first_half(demos: Demonstrations, config) -> Demonstrations:
    """The first half of the frames (the image pipelines train on it, test on the rest)."""
    return demos.select(slice(0, len(demos) // 2))
