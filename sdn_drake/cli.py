"""sdn-drake: identify hybrid PID controllers from demonstrations, and run them in Drake.

Each pipeline command writes one output folder (replaced atomically, never a folder you made)
and takes its settings from ``--config FILE.yaml`` (``--print-config`` prints the defaults as
such a file) with ``--seed``/``--seeds``/``--workers``/``--executor``/``--quick`` on top.
"""

import argparse
import logging
import signal
import sys
from pathlib import Path

from sdn_drake import __version__
from sdn_drake.checkpoint import CheckpointError
from sdn_drake.checks import SEED_LIMIT, TrainingDiverged
from sdn_drake.config import ConfigError, dump_config, load_config, overlay_changes
from sdn_drake.demonstrations import DemonstrationError
from sdn_drake.diagrams.plant import PlantModelError
from sdn_drake.families import StartError
from sdn_drake.files import OutputFolderError
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.registry import PIPELINES

USER_ERRORS = (CheckpointError, ConfigError, DemonstrationError, OutputFolderError,
               PlantModelError, StartError, TrainingDiverged)


class Interrupted(BaseException):
    """Raised in the main process by SIGINT, SIGTERM or SIGHUP, so that every stage unwinds
    (workers terminated, partial output removed) and no ``except Exception`` swallows it."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (and exit status 2) instead of usage plus error."""

    def error(self, message):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def _number(parse, accept, expected: str):
    """An argparse type: ``parse(text)`` (int or float) where ``accept`` takes it, else an
    error saying ``expected``."""
    def convert(text: str):
        try:
            value = parse(text)
        except ValueError:
            kind = "a whole number" if parse is int else "a number"
            raise argparse.ArgumentTypeError(f"must be {kind}, got {text!r}") from None
        if not accept(value):
            raise argparse.ArgumentTypeError(f"must be {expected}, got {text}")
        return value
    return convert


_positive_int = _number(int, lambda v: v >= 1, ">= 1")
_positive_float = _number(float, lambda v: 0 < v < float("inf"), "> 0 (seconds)")
_seed = _number(int, lambda v: 0 <= v < SEED_LIMIT, "in [0, 2^31)")


def _execution_options(p: argparse.ArgumentParser):
    """--workers, --executor and --ray-address (the ``execution`` settings)."""
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="parallel worker processes on this machine, or CPUs of the Ray "
                   "instance started without --ray-address (default: min(2, cores))")
    p.add_argument("--executor", choices=["local", "ray"], default=None,
                   help="run the jobs (restarts, evaluations, sweep runs) in local processes "
                   "(default) or as Ray tasks (needs `pip install sdn-drake[ray]`); the same "
                   "numbers either way")
    p.add_argument("--ray-address", metavar="ADDRESS", default=None,
                   help="with --executor ray: the cluster to run on (host:port, or 'auto'); "
                   "default: a Ray instance on this machine, stopped after each stage")


def _output_options(p: argparse.ArgumentParser, required: bool = False,
                    what: str = "output folder: new, or one sdn-drake wrote (replaced "
                    "atomically)", force: bool = True):
    """--out, --force (unless not ``force``) and --no-progress."""
    p.add_argument("--out", type=Path, required=required, help=what)
    if force:
        p.add_argument("--force", action="store_true", help="replace --out even if it is a "
                       "non-empty folder sdn-drake did not create")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def _settings_options(p: argparse.ArgumentParser, what: str):
    """--config, --print-config, --seed and --quick: the settings of a command that takes a
    config (``what`` says what --print-config prints)."""
    p.add_argument("--config", type=Path, help="settings as YAML (see --print-config)")
    p.add_argument("--print-config", action="store_true",
                   help=f"print the settings ({what}) as YAML and exit")
    p.add_argument("--seed", type=_seed, default=None, help="base seed (default 0)")
    p.add_argument("--quick", action="store_true",
                   help="small settings for CI and tests (a smoke test, not an identification)")
    _execution_options(p)
    _output_options(p)


def _pipeline_options(p: argparse.ArgumentParser, restarts: str):
    p.add_argument("--seeds", type=_positive_int, default=None,
                   help=f"number of SDN restarts ({restarts})")
    _settings_options(p, "defaults, --config and the options below")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sdn-drake", description=__doc__.split("\n")[0])
    parser.add_argument("--version", action="version", version=f"sdn-drake {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-v: info, -vv: debug; Drake's log too)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)
    for name, task in PIPELINES.items():
        _pipeline_options(sub.add_parser(name, help=task.help), task.restarts)
    w = sub.add_parser("sweep", help="the ablation of the paper's Figure 3 (resumable)")
    w.add_argument("task", choices=["inspection"], help="the task to sweep")
    w.add_argument("--repeats", type=_positive_int, default=10, help="runs per setting")
    w.add_argument("--epochs", type=_positive_int, default=60, help="epochs per run")
    w.add_argument("--inits", nargs="+", choices=["goals", "random"], default=["goals", "random"],
                   help="initialisations to sweep (default both)")
    w.add_argument("--seed", type=_seed, default=0,
                   help="run r of every setting trains with seed S + r (default 0)")
    _execution_options(w)
    _output_options(w, required=True, what="sweep folder (reused to resume after a stop)",
                    force=False)
    i = sub.add_parser("identify", help="identify a hybrid controller (PID laws, or laws "
                       "linear in their weights over named features) from your own "
                       "demonstrations (.npz or .csv)")
    i.add_argument("demos", type=Path, nargs="?",
                   help="demonstrations: .npz (sdn-drake) or .csv (header q0.., v0.., u0.., "
                   "episode, optional time and mode); required")
    i.add_argument("--family", type=Path,
                   help="the law family as YAML: PidLawFamily fields, or 'law: linear' and "
                   "LinearLawFamily fields (required)")
    i.add_argument("--modes", default=None,
                   help="number of modes, or 'auto' to choose it from the data (default auto)")
    i.add_argument("--plant", default=None,
                   help="model file (.sdf/.urdf, or package:// URL) of the plant: its "
                   "actuation is checked against the family, a linear family's plant terms "
                   "read it, and every mode is analysed on it")
    i.add_argument("--period", type=_positive_float, default=None,
                   help="control period (s) for a CSV without a time column")
    i.add_argument("--restarts", type=_positive_int, default=None,
                   help="final fits, the one of lowest NLL kept (default 5; 2 with --quick)")
    _settings_options(i, "defaults, --config and the options")
    o = sub.add_parser("options", help="re-use an SDN's modes as options on a task no "
                       "demonstration shows: a learned scheduler beside a raw-action learner "
                       "(needs `pip install 'sdn-drake[rl]'`)")
    o.add_argument("task", choices=["pendulum", "inspection"],
                   help="pendulum: swing up with 1.5 N·m; inspection: visit the components in a "
                   "new order")
    o.add_argument("--checkpoint", type=Path, default=None,
                   help="the SDN checkpoint whose modes are the options (the pendulum's or the "
                   "inspection's sdn.npz); required")
    _settings_options(o, "defaults, --config and the options below")
    a = sub.add_parser("analyse", help="per-mode stability analysis of an SDN checkpoint: of "
                       "the pendulum family, or with --plant of any family on any plant")
    a.add_argument("checkpoint", type=Path, help="an SDN checkpoint (.npz)")
    a.add_argument("--plant", default=None,
                   help="model file (.sdf/.urdf, or package:// URL): analyse every mode held "
                   "fixed on this plant (equilibria, Linearize, region of attraction) instead "
                   "of the pendulum analysis")
    a.add_argument("--swing-up-episodes", type=_positive_int, default=100,
                   help="SDN swing-ups simulated for the composition check")
    a.add_argument("--seed", type=_seed, default=0, help="seed of the swing-up start states")
    _output_options(a, required=True)
    return parser


def _execution(args, execution: ExecutionConfig) -> ExecutionConfig:
    """``execution`` with --workers, --executor and --ray-address on top, validated."""
    for option in ("workers", "executor", "ray_address"):
        if getattr(args, option) is not None:
            setattr(execution, option, getattr(args, option))
    try:
        execution.check()
    except ValueError as err:
        raise ConfigError(f"execution: {err}") from err
    return execution


def _settings(config_class, args):
    """The config from --config (or the defaults), with --quick's small settings on top."""
    config = load_config(config_class, args.config) if args.config else config_class()
    if args.quick:
        overlay_changes(config, config_class(), config_class.quick())
    return config


def _pipeline_config(config_class, args):
    """The config from --config (or the defaults), then --quick and the shared options."""
    config = _settings(config_class, args)
    for option, name in (("seed", "seed"), ("seeds", "num_seeds")):
        if getattr(args, option) is not None:
            setattr(config, name, getattr(args, option))
    config.check()
    _execution(args, config.execution)
    return config


def _command_config(config_class, args, options: tuple[str, ...], source: str):
    """The config from --config (or the defaults) and --quick, then the command's ``options``
    (each the config field of the same name) and the execution options, checked; an error
    names ``source`` (where a wrong value can come from)."""
    config = _settings(config_class, args)
    for option in options:
        if getattr(args, option) is not None:
            setattr(config, option, getattr(args, option))
    try:
        config.check()
    except ValueError as err:
        raise ConfigError(f"{source}: {err}") from err
    _execution(args, config.execution)
    return config


def _identify(args):
    from sdn_drake.demonstrations import read_demonstrations
    from sdn_drake.families import load_family
    from sdn_drake.tasks.identify import IdentifyConfig, run_identify

    config = _command_config(IdentifyConfig, args, ("seed", "restarts", "modes"),
                             "--modes/--config")
    if args.print_config:
        print(dump_config(config), end="")
        return
    if args.demos is None or args.family is None:
        raise ConfigError("identify needs the demonstrations file and --family FAMILY.yaml "
                          "(only --print-config runs without them)")
    if args.out is None:
        raise OutputFolderError("--out is required (the output folder)")
    family = load_family(args.family)
    demos = read_demonstrations(args.demos, args.period)
    inputs = [args.demos, args.family] + [path for path in (args.config, args.plant)
                                          if path and Path(path).exists()]
    result = run_identify(demos, family, args.out, config, plant=args.plant,
                          progress=not args.no_progress, force=args.force, inputs=inputs)
    print(f"{result.num_modes} modes; report: {args.out / 'report.md'}")


def _options(args):
    try:
        import stable_baselines3  # noqa: F401  (the learners import it in their workers)

        from sdn_drake.tasks.options import CONFIGS, run_options_pipeline, summary_lines
    except ImportError as err:
        detail = "" if "sdn-drake[rl]" in str(err) else f" ({err})"
        raise ConfigError(f"needs the rl extra (gymnasium, stable-baselines3): pip install "
                          f"'sdn-drake[rl]'{detail}") from None
    config = _command_config(CONFIGS[args.task], args, ("seed",), "--seed/--config")
    if args.print_config:
        print(dump_config(config), end="")
        return
    if args.checkpoint is None:
        raise ConfigError("options needs --checkpoint CKPT.npz (an SDN of the task; only "
                          "--print-config runs without it)")
    if args.out is None:
        raise OutputFolderError("--out is required (the output folder)")
    metrics = run_options_pipeline(config, args.checkpoint, args.out,
                                   progress=not args.no_progress, force=args.force,
                                   inputs=[args.config] if args.config else [])
    for line in summary_lines(metrics):
        print(line)
    print(f"report: {args.out / 'report.md'}")


def _configure_logging(verbosity: int):
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbosity, 2)]
    logging.basicConfig(level=level, format="%(levelname)s:%(name)s:%(message)s")
    logging.getLogger("drake").setLevel(level)      # pydrake routes Drake's log here


def _pipeline(args):
    """One of the shipped experiments (:data:`~sdn_drake.tasks.registry.PIPELINES`)."""
    config_class, run, summary_line = PIPELINES[args.command].load()
    config = _pipeline_config(config_class, args)
    if args.print_config:
        print(dump_config(config), end="")
        return
    if args.out is None:
        raise OutputFolderError("--out is required (the output folder)")
    result = run(args.out, config, progress=not args.no_progress, force=args.force,
                 inputs=[args.config] if args.config else [])
    print(summary_line(result))
    print(f"report: {args.out / 'report.md'}")


def _sweep(args):
    from sdn_drake.tasks.sweep import run_inspection_sweep

    run_inspection_sweep(args.out, args.repeats, _execution(args, ExecutionConfig()),
                         args.epochs, progress=not args.no_progress,
                         inits=tuple(args.inits), seed=args.seed)
    print(f"summary: {args.out / 'sweep.md'}")


def _analyse(args):
    if args.plant is not None:
        from sdn_drake.tasks.stability import analyse_plant_to_folder

        analyse_plant_to_folder(args.checkpoint, args.plant, args.out, force=args.force)
    else:
        from sdn_drake.analysis import PendulumAnalysisConfig
        from sdn_drake.tasks.stability import analyse_to_folder

        analyse_to_folder(args.checkpoint, args.out, force=args.force,
                          config=PendulumAnalysisConfig(swing_up_episodes=args.swing_up_episodes,
                                                        seed=args.seed),
                          progress=not args.no_progress)
    print(f"report: {args.out / 'stability.md'}")


COMMANDS = {"identify": _identify, "options": _options, "sweep": _sweep, "analyse": _analyse}


def _run(args) -> int:
    COMMANDS.get(args.command, _pipeline)(args)
    return 0


def main(argv=None) -> int:
    def stop(signum, _frame):
        # A second signal while unwinding is ignored: the clean-up in progress finishes.
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(s, signal.SIG_IGN)
        raise Interrupted(signum)

    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, stop)
    args = build_parser().parse_args(argv)
    _configure_logging(args.verbose)
    from sdn_drake.tasks.sweep import SweepError

    try:
        return _run(args)
    except (*USER_ERRORS, SweepError) as err:
        print(f"sdn-drake {args.command}: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"sdn-drake {args.command}: {err.filename or ''}: {err.strerror or err}",
              file=sys.stderr)
        return 2
    except Interrupted as err:
        print(f"sdn-drake {args.command}: stopped by {err}; the previous output is unchanged",
              file=sys.stderr)
        return 128 + err.signum


if __name__ == "__main__":
    sys.exit(main())
