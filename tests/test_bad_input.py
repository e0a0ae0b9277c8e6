"""The fixed bad-input list: one parametrised test per surface (checkpoints, demonstrations,
Policy inputs, Drake systems, CLI output folders and errors), each asserting the exact error
type and that the message names the file, field or port."""

import contextlib
import dataclasses
import io
import json
import math
import os
import re
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import sdn_drake
from sdn_drake.checkpoint import CheckpointError, read_checkpoint
from sdn_drake.cli import main
from sdn_drake.demonstrations import DemonstrationError, Demonstrations
from sdn_drake.files import MARKER, OutputFolderError, atomic_output_dir, remove_stale_partials
from sdn_drake.models.io import save_model
from sdn_drake.models.networks import SwitchingDensityNetwork
from sdn_drake.features import StateEncoderSpec
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.systems import PendulumEnergyTeacher, SdnController



@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "sdn.npz"
    save_model(SwitchingDensityNetwork(StateEncoderSpec(), GYM_PENDULUM.law_family()), path)
    return path


def _rewrite(path, out, config=None, arrays=None, fmt="sdn-drake-checkpoint-v2"):
    """A copy of checkpoint ``path`` at ``out`` with its config or arrays replaced."""
    with np.load(path) as f:
        stored = {k: f[k] for k in f.files}
    if config is not None:
        stored["config"] = np.array(config if isinstance(config, str) else json.dumps(config))
    for name, value in (arrays or {}).items():
        stored[f"array/{name}"] = value
    stored["format"] = np.array(fmt)
    np.savez(out, **stored)
    return out


def _config(path):
    return read_checkpoint(path)[1]


def _bad_checkpoints(path, tmp):
    config = _config(path)
    weight = np.load(path)["array/encoder.net.0.weight"]
    yield "missing", tmp / "missing.npz", "no such checkpoint"
    (tmp / "corrupt.npz").write_bytes(path.read_bytes()[:300])
    yield "corrupt zip", tmp / "corrupt.npz", "corrupt checkpoint"
    np.savez(tmp / "other.npz", x=np.zeros(3))
    yield "not ours", tmp / "other.npz", "not an sdn-drake checkpoint"
    yield "old format", _rewrite(path, tmp / "v1.npz", fmt="sdn-drake-checkpoint-v1"), \
        "checkpoint-v1 is not read"
    np.savez(tmp / "pickled.npz", format=np.array("sdn-drake-checkpoint-v2"),
             config=np.array([{"model": "sdn"}], dtype=object))
    yield "pickled", tmp / "pickled.npz", "Python objects"
    yield "config not JSON", _rewrite(path, tmp / "json.npz", config="{nope"), "not JSON"
    yield "config a list", _rewrite(path, tmp / "list.npz", config=[1, 2]), "config must be a mapping"
    for field, value, message in (("model", "cnn", "config.model"),
                                  ("num_modes", "3", "config.num_modes"),
                                  ("num_modes", None, "config.num_modes"),
                                  ("encoder", None, "config.encoder"),
                                  ("family", [1], "config.family"),
                                  ("target", "goal", "config.target")):
        bad = dict(config, **{field: value})
        yield f"{field}={value!r}", _rewrite(path, tmp / f"{field}.npz", config=bad), message
    missing = {k: v for k, v in config.items() if k != "family"}
    yield "missing field", _rewrite(path, tmp / "nofamily.npz", config=missing), "field 'family'"
    wrong_type = dict(config, family=dict(config["family"], action_limit="two"))
    yield "string for number", _rewrite(path, tmp / "str.npz", config=wrong_type), "config.family"
    huge = dict(config, encoder={"type": "state", "hidden": [50_000_000, 16, 16]})
    yield "5e7 hidden units", _rewrite(path, tmp / "huge.npz", config=huge), "has shape"
    yield "complex weights", _rewrite(path, tmp / "complex.npz", arrays={
        "encoder.net.0.weight": weight.astype(complex)}), "real floating point"
    nan = weight.copy()
    nan[0, 0] = np.nan
    yield "NaN weights", _rewrite(path, tmp / "nan.npz", arrays={"encoder.net.0.weight": nan}), \
        "'encoder.net.0.weight' holds NaN"
    yield "wrong shape", _rewrite(path, tmp / "shape.npz", arrays={
        "encoder.net.0.weight": weight[:5]}), "'encoder.net.0.weight' has shape"
    yield "zero std", _rewrite(path, tmp / "std.npz", arrays={
        "encoder.feature_std": np.zeros(3)}), "'encoder.feature_std' must be > 0"
    with zipfile.ZipFile(tmp / "bomb.npz", "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("format.npy", "w") as f:
            np.lib.format.write_array(f, np.array("sdn-drake-checkpoint-v2"))
        with z.open("array/x.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array(f, np.zeros(2 ** 26))        # 512 MiB of zeros
    yield "decompression bomb", tmp / "bomb.npz", "would expand to 512 MiB"


def test_every_bad_checkpoint_gets_a_clear_checkpoint_error(checkpoint, tmp_path):
    cases = list(_bad_checkpoints(checkpoint, tmp_path))
    assert len(cases) >= 20
    for name, path, message in cases:
        with pytest.raises(CheckpointError) as err:
            sdn_drake.load(path)
        text = str(err.value)
        assert str(path) in text, (name, text)
        assert message in text, (name, text)
        assert "allow_pickle" not in text, (name, text)


def _demo_arrays(n=12):
    rng = np.random.default_rng(0)
    return dict(states=rng.normal(size=(n, 2)), actions=rng.normal(size=(n, 1)),
                time=np.tile(np.arange(n // 2) * 0.05, 2), episode=np.repeat([0, 1], n // 2))


@pytest.mark.parametrize("change,message", [
    (lambda d: d.update(actions=d["actions"][:5]), "actions has 5 rows"),
    (lambda d: d.update(states=d["states"][:, :1]), "columns"),
    (lambda d: d["states"].__setitem__((4, 1), np.nan), "states has NaN or inf (first at row 4)"),
    (lambda d: d["time"].__setitem__(3, 0.0), "row 3"),
    (lambda d: d.update(episode=np.array([0, 0, 1, 1, 0, 0, 0, 0, 1, 1, 1, 1])), "contiguous"),
    (lambda d: d.update(teacher_mode=np.r_[np.zeros(11), np.nan]), "teacher_mode must hold"),
    (lambda d: d.update(images=np.zeros((12, 4, 4, 3))), "images must be uint8"),
    (lambda d: d.update(states=d["states"].astype(complex)), "real numbers"),
    (lambda d: d.update(metadata=[1]), "metadata must be a dict"),
])
def test_bad_demonstrations_are_refused(change, message):
    arrays = _demo_arrays()
    change(arrays)
    with pytest.raises(DemonstrationError, match="demonstrations: .*" + _escape(message)):
        Demonstrations(**arrays)


def _escape(text):
    return re.escape(text)


def test_bad_demonstration_files_name_the_file(tmp_path):
    path = tmp_path / "d.npz"
    Demonstrations(**_demo_arrays()).save(path)
    stored = dict(np.load(path))
    stored["metadata"] = np.array("{broken")
    np.savez(path, **stored)
    with pytest.raises(DemonstrationError, match=f"{path}: metadata is not JSON"):
        Demonstrations.load(path)
    stored["metadata"] = np.array("{}")
    stored["time"] = stored["time"][::-1].copy()
    np.savez(path, **stored)
    with pytest.raises(DemonstrationError, match=f"{path}: time must increase"):
        Demonstrations.load(path)
    arrays = _demo_arrays()
    arrays["episode"] = np.r_[np.zeros(len(arrays["episode"]) - 1), 1]
    arrays["time"] = np.arange(len(arrays["time"])) * 0.05
    Demonstrations(**arrays).save(path)            # fine as a dataset, not to learn from:
    with pytest.raises(DemonstrationError, match=f"{path}: row .*: episode 1 has one sample"):
        sdn_drake.read_demonstrations(path)


@pytest.mark.parametrize("call,message", [
    (lambda p: p.act([0.1, 0.2, 0.3]), "with 2 entries"),
    (lambda p: p.act([np.nan, 0.0]), "NaN"),
    (lambda p: p.act(["a", "b"]), "real numbers"),
    (lambda p: p.mode(np.zeros((5, 3))), "with 2 entries"),
    (lambda p: p.parameters(-1), "mode must be an integer in [0, 3)"),
    (lambda p: p.parameters(3), "mode must be an integer in [0, 3)"),
    (lambda p: p.parameters(True), "mode must be an integer"),
    (lambda p: p.parameters(1.0), "mode must be an integer"),
    (lambda p: p.check_image(np.zeros((64, 64, 3), np.uint8)), "state-input checkpoint"),
])
def test_bad_policy_inputs(checkpoint, call, message):
    with pytest.raises(ValueError, match=_escape(message)):
        call(sdn_drake.load(checkpoint))


@pytest.mark.parametrize("make", [lambda c: SdnController(c), lambda c: PendulumEnergyTeacher()])
def test_drake_systems_refuse_non_finite_states_naming_the_port(checkpoint, make):
    controller = make(checkpoint)
    context = controller.CreateDefaultContext()
    controller.GetInputPort("state").FixValue(context, [math.inf, 0.0])
    with pytest.raises(ValueError, match="input port 'state'.*NaN or inf"):
        controller.EvalUniquePeriodicDiscreteUpdate(context)


# ------------------------------------------------------------------ CLI and output folders
@dataclasses.dataclass
class _Run:
    returncode: int
    stdout: str
    stderr: str


def _cli(*args, cwd=None) -> _Run:
    """``sdn-drake ARGS`` run in this process (from ``cwd``): its exit status and what it
    printed. (The command's own signal handlers are put back afterwards; the command as a
    process of its own is tests/test_signals.py's.)"""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    out, err, here = io.StringIO(), io.StringIO(), os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exit_:            # argparse's own errors
                code = exit_.code
    finally:
        os.chdir(here)
        for s, handler in handlers.items():
            signal.signal(s, handler)
    return _Run(code, out.getvalue(), err.getvalue())


def _one_line_error(result, *fragments):
    assert result.returncode == 2, result
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_output_folders_that_would_hurt_are_refused(checkpoint, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("x")
    a_file = tmp_path / "f.txt"
    a_file.write_text("keep me")
    run_folder = checkpoint.parent
    cases = [
        (["pendulum", "--quick", "--out", mine], ["did not create", "--force"]),
        (["pendulum", "--quick", "--out", a_file], ["not a folder"]),
        (["pendulum", "--quick", "--out", ""], ["current directory"]),
        (["pendulum", "--quick", "--out", "."], ["current directory"]),
        (["pendulum", "--quick", "--out", a_file / "sub"], ["is a file"]),
        (["analyse", checkpoint, "--out", run_folder], ["holds this command's input"]),
        (["pendulum", "--quick", "--seed", "-1", "--out", tmp_path / "x"], ["--seed"]),
        (["pendulum", "--config", tmp_path / "none.yaml", "--out", tmp_path / "x"],
         ["none.yaml", "cannot read"]),
        (["analyse", tmp_path / "nope.npz", "--out", tmp_path / "y"], ["no such checkpoint"]),
        (["sweep", "inspection", "--out", mine], ["did not create"]),
        (["identify", "--out", tmp_path / "z"], ["needs the demonstrations file and --family"]),
    ]
    for args, fragments in cases:
        _one_line_error(_cli(*args, cwd=tmp_path), *fragments)
    assert (mine / "thesis.tex").read_text() == "x" and a_file.read_text() == "keep me"
    assert checkpoint.is_file()
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


def test_a_bad_config_file_is_one_line_naming_the_field(tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text("seed: 0\nsdn:\n  epochs: many\n")
    _one_line_error(_cli("pendulum", "--config", config, "--out", tmp_path / "o"),
                    str(config), "epochs")
    config.write_text("num_seeds: 0\n")
    _one_line_error(_cli("pendulum", "--config", config, "--out", tmp_path / "o"),
                    "num_seeds must be >= 1")


@pytest.mark.parametrize("text, fragments", [
    ("seed: [1\n", ["not valid YAML at line 2", "expected ',' or ']'"]),
    ("sdn: 3\n", ["field 'sdn'", "a mapping of its fields"]),
    ("", ["the config file is empty"]),
    ("- 1\n", ["expected a mapping of PendulumPipelineConfig fields", "got a list"]),
    ("sdn: {temperature: {start: x}}\n", ["field 'sdn.temperature.start'"]),
    ("seed: 1\nseed: 2\n", ["not valid YAML at line 2", "the key 'seed' is given twice"]),
])
def test_malformed_config_files_are_config_errors_naming_the_file(tmp_path, text, fragments):
    from sdn_drake.config import ConfigError, load_config
    from sdn_drake.tasks.pendulum import PendulumPipelineConfig
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as error:
        load_config(PendulumPipelineConfig, path)
    for fragment in [str(path), *fragments]:
        assert fragment in str(error.value), str(error.value)


def test_a_scalar_for_a_list_is_refused_not_split_into_characters(tmp_path):
    from sdn_drake.config import ConfigError, load_config
    from sdn_drake.laws import PidLawFamily
    path = tmp_path / "family.yaml"
    path.write_text("learned: kp\n")
    with pytest.raises(ConfigError, match=r"field 'learned' must be a list \(for example \[kp\]"):
        load_config(PidLawFamily, path)


def test_quick_applies_on_top_of_a_config_file(tmp_path):
    """--quick changes what quick() changes and keeps the file's other settings; alone it is
    exactly quick()."""
    from sdn_drake.config import overlay_changes
    from sdn_drake.tasks.identify import IdentifyConfig
    from sdn_drake.tasks.inspection import InspectionPipelineConfig
    from sdn_drake.tasks.pendulum import PendulumPipelineConfig
    from sdn_drake.tasks.suitcase import SuitcasePipelineConfig
    for schema in (PendulumPipelineConfig, InspectionPipelineConfig, SuitcasePipelineConfig,
                   IdentifyConfig):
        assert overlay_changes(schema(), schema(), schema.quick()) == schema.quick()
    (tmp_path / "c.yaml").write_text("seed: 3\nsdn: {regulariser_weight: 0.2}\n")
    printed = _cli("pendulum", "--config", tmp_path / "c.yaml", "--quick", "--print-config")
    assert printed.returncode == 0, printed.stderr
    assert "seed: 3\n" in printed.stdout and "num_seeds: 2\n" in printed.stdout
    assert "  epochs: 40\n" in printed.stdout and "  regulariser_weight: 0.2\n" in printed.stdout


def test_a_script_without_a_main_guard_is_told_what_to_do(tmp_path):
    """Spawned workers import the script again; the error says to guard it, not only that
    the process pool broke."""
    script = tmp_path / "unguarded.py"
    script.write_text("import math\nfrom sdn_drake.tasks.execution import ExecutionConfig, "
                      "run_jobs\nprint(list(run_jobs(math.sqrt, [(4.0,)], "
                      "ExecutionConfig(workers=1))))\n")
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                            timeout=120, cwd=tmp_path)
    assert result.returncode != 0
    assert 'if __name__ == "__main__":' in result.stderr.strip().splitlines()[-1]
    script.write_text("import math\nfrom sdn_drake.tasks.execution import ExecutionConfig, "
                      "run_jobs\nif __name__ == '__main__':\n    print(list(run_jobs("
                      "math.sqrt, [(4.0,)], ExecutionConfig(workers=1))))\n")
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                            timeout=120, cwd=tmp_path)
    assert result.returncode == 0 and result.stdout == "[2.0]\n", result.stderr


def test_printed_config_is_a_valid_config_file(tmp_path):
    printed = _cli("inspection", "--print-config", "--quick")
    assert printed.returncode == 0
    (tmp_path / "c.yaml").write_text(printed.stdout)
    again = _cli("inspection", "--print-config", "--config", tmp_path / "c.yaml")
    assert again.returncode == 0 and again.stdout == printed.stdout


def test_sdn_drake_folders_are_replaced_and_others_need_force(tmp_path):
    out = tmp_path / "run"
    with atomic_output_dir(out) as work:
        (work / "a.txt").write_text("first")
    assert (out / MARKER).is_file() and (out / "a.txt").read_text() == "first"
    with pytest.raises(RuntimeError):
        with atomic_output_dir(out) as work:
            (work / "a.txt").write_text("half-written")
            raise RuntimeError("stop")
    assert (out / "a.txt").read_text() == "first"
    with atomic_output_dir(out) as work:
        (work / "b.txt").write_text("second")
    assert not (out / "a.txt").exists() and (out / "b.txt").read_text() == "second"
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "notes").write_text("n")
    with pytest.raises(OutputFolderError, match="did not create"):
        with atomic_output_dir(theirs):
            pass
    with atomic_output_dir(theirs, force=True) as work:
        (work / "c.txt").write_text("forced")
    assert (theirs / "c.txt").is_file()
    assert oct((out / "b.txt").stat().st_mode & 0o777) != "0o600"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "theirs"]


def test_stale_partial_folders_of_dead_processes_are_removed(tmp_path):
    out = tmp_path / "run"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f".run.partial-{dead}-abc"
    live = tmp_path / f".run.partial-{os.getpid()}-abc"
    stale.mkdir()
    live.mkdir()
    remove_stale_partials(out)
    assert not stale.exists() and live.exists()


def test_review_found_inputs_are_named_or_read(tmp_path, checkpoint):
    from sdn_drake.demonstrations import read_csv
    from sdn_drake.features import ImageEncoderSpec
    from sdn_drake.laws import PidLawFamily
    from sdn_drake.tasks.pendulum import PendulumPipelineConfig
    rows = "q0,v0,u0,episode\n0,0,1,0\n1,0,1,0\n2,0,1,0\n"
    bom = tmp_path / "excel.csv"
    bom.write_text("\ufeff" + rows, encoding="utf-8")          # Excel's "CSV UTF-8"
    assert len(read_csv(bom, period=0.05)) == 3
    huge = tmp_path / "huge.csv"
    huge.write_text(rows.replace("1,0,1,0\n2,0,1,0", "1,0,1,1e30\n2,0,1,1e30"))
    with pytest.raises(DemonstrationError, match=r"line 3, column 'episode': 1e\+30 is not a whole"):
        read_csv(huge, period=0.05)
    with pytest.raises(DemonstrationError, match="time has no rows"):
        Demonstrations(np.zeros((3, 2)), np.zeros((3, 1)), np.array(0.0), np.zeros(3, int))
    with pytest.raises(ValueError, match="ragged sequence"):
        sdn_drake.load(checkpoint).act([[1.0, 2.0], [3.0]])
    with pytest.raises(ValueError, match=re.escape("PendulumPipelineConfig.seed must be in "
                                                   "[0, 2^31)")):
        PendulumPipelineConfig(seed=2 ** 40)
    image_sdn = tmp_path / "image.npz"
    save_model(SwitchingDensityNetwork(ImageEncoderSpec(image_size=16, channels=[4],
                                                        kernels=[3], strides=[2], dense=8),
                                       PidLawFamily(num_joints=2, learned=["reference"],
                                                    fixed={"kp": [-1.0, -1.0]}), 2),
               image_sdn)
    policy = sdn_drake.load(image_sdn)
    images = np.zeros((2, 16, 16, 3), np.uint8)
    assert policy.action(np.zeros((2, 4)), images).shape == (2, 2)
    with pytest.raises(ValueError, match=r"state has shape \(3, 4\) for a batch of 2 images"):
        policy.action(np.zeros((3, 4)), images)


def _rewrite_member(source, target, name, data):
    """A copy of the npz ``source`` at ``target`` with member ``name`` replaced by ``data``
    (bytes), or added when ``source`` has no such member."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w") as dst:
        for item in src.infolist():
            dst.writestr(item.filename, data if item.filename == name else src.read(item))
        if name not in src.namelist():
            dst.writestr(name, data)
    return target


def test_checkpoints_whose_members_lie_are_named_not_allocated(checkpoint, tmp_path):
    """A member whose .npy header claims 10^11 elements (745 GiB), a member that is not an
    .npy array, a config nested 100,000 deep, a FIFO named x.npz, and no path at all: each a
    CheckpointError naming the file (or what was given), nothing allocated."""
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (100000000000,), }"
    header = header.ljust(117) + "\n"
    huge = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode()
    cases = [(_rewrite_member(checkpoint, tmp_path / "huge.npz", "format.npy", huge),
              "claims an array of shape (100000000000,)"),
             (_rewrite_member(checkpoint, tmp_path / "raw.npz", "notes", b"raw bytes"),
              "member 'notes' is not an array (.npy)")]
    arrays = dict(np.load(checkpoint))
    arrays["config"] = np.array("[" * 100_000 + "]" * 100_000)
    np.savez(tmp_path / "deep.npz", **arrays)
    cases.append((tmp_path / "deep.npz", "config is nested too deeply"))
    os.mkfifo(tmp_path / "fifo.npz")
    cases.append((tmp_path / "fifo.npz", "is not a regular file"))
    for path, message in cases:
        with pytest.raises(CheckpointError) as err:
            sdn_drake.load(path)
        assert str(path) in str(err.value) and message in str(err.value), str(err.value)
    with pytest.raises(CheckpointError, match="a checkpoint is a path to an .npz file .* None"):
        sdn_drake.load(None)


def test_review_campaign_inputs_get_one_clear_error(tmp_path):
    """The rest of the campaign's list: a metadata list, mode logs of 1e30 and 2.6, a folder as
    demonstrations, a family's fixed value given as text, an empty image batch."""
    from sdn_drake.config import ConfigError, config_from_yaml
    from sdn_drake.demonstrations import from_drake_logs, read_demonstrations
    from sdn_drake.laws import PidLawFamily

    class Log:
        def __init__(self, values):
            self._values = np.asarray(values, dtype=float)

        def sample_times(self):
            return np.arange(self._values.shape[1]) * 0.05

        def data(self):
            return self._values

    states, actions = Log(np.zeros((2, 10))), Log(np.zeros((1, 10)))
    with pytest.raises(DemonstrationError, match=r"metadata must be a dict .* got list \[1, 2\]"):
        from_drake_logs(states, actions, 0.05, metadata=[1, 2])
    for value in (1e30, 2.6):
        with pytest.raises(DemonstrationError, match=re.escape(
                f"mode_log: {value:g} at t = 0 s is not a whole number")):
            from_drake_logs(states, actions, 0.05, mode_log=Log(np.full((1, 10), value)))
    (tmp_path / "logs.npz").mkdir()
    with pytest.raises(DemonstrationError, match="logs.npz: is a folder, not a demonstrations"):
        read_demonstrations(tmp_path / "logs.npz")
    with pytest.raises(ConfigError, match="field 'fixed.kp' must be a list, got the string 'abc'"):
        config_from_yaml(PidLawFamily, "learned: [kd]\nfixed: {kp: abc}\n", "family.yaml")


def test_an_empty_image_batch_is_named(tmp_path):
    from sdn_drake.features import ImageEncoderSpec
    from sdn_drake.laws import PidLawFamily
    family = PidLawFamily(num_joints=1)
    encoder = ImageEncoderSpec()
    model = SwitchingDensityNetwork(encoder, family, 2)
    save_model(model, tmp_path / "image.npz")
    policy = sdn_drake.load(tmp_path / "image.npz")
    size = policy.image_size
    with pytest.raises(ValueError, match=r"the batch of images is empty \(shape \(0, "):
        policy.mode(np.zeros((0, size, size, 3), np.uint8))


def test_a_report_shows_html_in_its_markdown_as_text(tmp_path):
    from sdn_drake.viz import write_html_report
    (tmp_path / "report.md").write_text("# run\n\nfile <script>alert(1)</script> <b>x</b>\n")
    page = write_html_report(tmp_path).read_text()
    assert "<script>" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "&lt;b&gt;x&lt;/b&gt;" in page


def test_an_output_that_cannot_be_written_is_refused_before_any_work(tmp_path, monkeypatch):
    """A folder that is not writable, a disk with too little space: refused before the block
    runs; a disk that fills up during the run: named, the previous output kept."""
    import errno
    import shutil
    from sdn_drake import files
    out = tmp_path / "out"
    with atomic_output_dir(out) as work:
        (work / "result.txt").write_text("first")
    ran = []
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if Path(path) == out
                        else real_access(path, mode))
    with pytest.raises(OutputFolderError, match="out: the folder is not writable"):
        with atomic_output_dir(out):
            ran.append(True)
    monkeypatch.setattr(os, "access", real_access)
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(files.shutil, "disk_usage",
                        lambda path: usage._replace(free=files.MIN_FREE_BYTES // 2))
    with pytest.raises(OutputFolderError, match=r"out: only 32 MiB free on its disk, less than the 64 MiB"):
        with atomic_output_dir(out):
            ran.append(True)
    monkeypatch.undo()
    assert ran == []
    with pytest.raises(OutputFolderError, match="out: the disk filled up while the output"):
        with atomic_output_dir(out) as work:
            raise OSError(errno.ENOSPC, "No space left on device")
    assert (out / "result.txt").read_text() == "first"
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]
