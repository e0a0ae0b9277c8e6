"""The executor setting: validated with errors that name it, Ray optional, a Ray cluster of
separate node processes on this machine giving the local executor's numbers, and what a job
sees where it runs (one torch thread, no semaphore a stop would leak)."""

import importlib.util
import multiprocessing.synchronize
import os
import secrets
import signal
import subprocess
import sys
import time

import pytest
import torch

from sdn_drake.cli import main
from sdn_drake.config import ConfigError, config_from_yaml
from sdn_drake.diagrams.pendulum import record_demonstrations
from sdn_drake.features import StateEncoderSpec
from sdn_drake.models.training import SdnConfig, train_sdn
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.systems import PendulumEnergyTeacher
from sdn_drake.tasks.execution import ExecutionConfig, run_in_process, run_jobs
from sdn_drake.tasks.pendulum import PendulumPipelineConfig
from test_signals import _alive, _children, _previous_output, _wait_for

NO_RAY = "the ray extra is not installed (pip install sdn-drake[ray])"
needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason=NO_RAY)


def test_bad_execution_settings_name_the_field(capsys):
    with pytest.raises(ValueError, match=r"executor must be one of \['local', 'ray'\], got "
                                         r"'rya'"):
        ExecutionConfig(executor="rya")
    with pytest.raises(ConfigError, match=r"cfg.yaml: execution: ExecutionConfig.executor must be one of"):
        config_from_yaml(PendulumPipelineConfig, "execution: {executor: rya}", "cfg.yaml")
    with pytest.raises(ConfigError, match=r"execution: ExecutionConfig.workers must be >= 1"):
        config_from_yaml(PendulumPipelineConfig, "execution: {workers: 0}", "cfg.yaml")
    with pytest.raises(ValueError, match=r"ray_address 'h:1' is only used with executor 'ray' "
                                         r"\(--executor ray\)"):
        ExecutionConfig(ray_address="h:1")
    assert main(["pendulum", "--print-config", "--ray-address", "h:1"]) == 2
    assert "execution: ray_address 'h:1' is only used" in capsys.readouterr().err


def test_jobs_in_this_process_train_with_one_torch_thread_as_a_worker_does():
    """identify's one-worker path: a torch thread per job (a worker's count, its bits), and
    the caller's thread count back afterwards, even after a failing job."""
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        assert list(run_in_process(torch.get_num_threads, [(), ()])) == [1, 1]
        assert torch.get_num_threads() == 2
        with pytest.raises(ZeroDivisionError):
            list(run_in_process(lambda: 1 / 0, [()]))
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def _progress_bars_hold_a_semaphore() -> bool:
    """In a worker: whether a (hidden) tqdm bar leaves a named semaphore behind it."""
    from tqdm import tqdm
    tqdm(disable=True).close()
    lock = tqdm.get_lock()
    return any(isinstance(held, multiprocessing.synchronize.SemLock)
               for held in getattr(lock, "locks", [lock]))


def test_a_workers_progress_bars_hold_no_semaphore_that_a_stop_would_leak():
    """A worker ended by a stopped command runs no clean-up: a semaphore tqdm made there was
    reported by the resource tracker as leaked, after the clean message."""
    assert list(run_jobs(_progress_bars_hold_a_semaphore, [()], ExecutionConfig(workers=1))) \
        == [False]


def test_without_ray_the_ray_executor_names_the_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)        # as if ray were not installed
    with pytest.raises(ValueError, match=r"executor 'ray' \(--executor ray\) needs `pip "
                                         r"install sdn-drake\[ray\]`"):
        ExecutionConfig(executor="ray")
    assert main(["sweep", "inspection", "--out", "unused", "--executor", "ray"]) == 2
    assert "needs `pip install sdn-drake[ray]`" in capsys.readouterr().err


def test_the_default_install_does_not_need_ray(tmp_path):
    script = ("import sys; sys.modules['ray'] = None\n"      # ray absent: import ray fails
              "from sdn_drake.cli import main\n"
              "from sdn_drake.tasks.execution import ExecutionConfig, run_jobs\n"
              "assert main(['pendulum', '--print-config']) == 0\n"
              "if __name__ == '__main__':\n"
              "    assert list(run_jobs(abs, [(-1,), (2,)], ExecutionConfig(workers=2))) "
              "== [1, 2]\n")
    (tmp_path / "no_ray.py").write_text(script)
    done = subprocess.run([sys.executable, str(tmp_path / "no_ray.py")], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def _training_jobs():
    demos = record_demonstrations(PendulumEnergyTeacher(action_noise=0.05), 400, seed=0,
                                  episode_steps=40)
    return [(demos, GYM_PENDULUM.law_family(), StateEncoderSpec(), SdnConfig(epochs=3), seed)
            for seed in range(3)]


def _assert_same_training(local, other):
    """Equal to 1e-9 relative: two local runs of the same seeded restart differ by up to a
    few 1e-16 (torch CPU kernels in different processes, see test_pendulum_pipeline), and so
    does a Ray run; every reported digit is the same."""
    for (model_a, history_a), (model_b, history_b) in zip(local, other, strict=True):
        a, b = model_a.state_dict(), model_b.state_dict()
        assert a.keys() == b.keys()
        for key in a:
            torch.testing.assert_close(a[key], b[key], rtol=1e-9, atol=1e-12)
        assert history_a["final_nll"] == pytest.approx(history_b["final_nll"], rel=1e-9)
        torch.testing.assert_close(torch.tensor(history_a["nll"]),
                                   torch.tensor(history_b["nll"]), rtol=1e-9, atol=0)


@needs_ray
@pytest.mark.ray
@pytest.mark.slow
def test_a_cluster_of_separate_node_processes_gives_the_local_numbers():
    import ray

    from sdn_drake.testing.cluster import LocalRayCluster

    jobs = _training_jobs()
    local = list(run_jobs(train_sdn, jobs, ExecutionConfig(workers=2)))
    with LocalRayCluster(worker_nodes=1, cpus_per_node=1) as cluster:
        ray.init(address=cluster.address)
        try:
            nodes = [n for n in ray.nodes() if n["Alive"]]
            where = ray.get(ray.remote(lambda: __import__("sdn_drake").__file__).remote())
        finally:
            ray.shutdown()
        assert len(nodes) == 2 and all(n["Resources"]["CPU"] == 1 for n in nodes)
        assert where == __import__("sdn_drake").__file__      # the nodes run this checkout
        on_cluster = ExecutionConfig(executor="ray", ray_address=cluster.address)
        on_ray = list(run_jobs(train_sdn, jobs, on_cluster))
        assert not ray.is_initialized()                  # disconnected, and the cluster
        assert list(run_jobs(abs, [(-1,)], on_cluster)) == [1]      # is still there
        with pytest.raises(ValueError, match="invalid literal") as raised:
            list(run_jobs(int, [("x",)], on_cluster))
        assert type(raised.value) is ValueError      # the job's own error, as locally
    _assert_same_training(local, on_ray)


@needs_ray
@pytest.mark.ray
@pytest.mark.slow
def test_a_ray_stage_stops_promptly_and_leaves_no_process(tmp_path):
    out = _previous_output(tmp_path / "run")
    process = subprocess.Popen(
        [sys.executable, "-m", "sdn_drake", "pendulum", "--quick", "--executor", "ray", "--out",
         str(out), "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1",     # a token, so none is saved in ~/.ray
                 RAY_AUTH_TOKEN=os.environ.get("RAY_AUTH_TOKEN", secrets.token_hex(16))))
    # A Ray worker (a child of the private instance's raylet) is training.
    _wait_for(lambda: any(_command(p).startswith("ray::TrainingJob")
                          for p in _descendants(process.pid)), timeout=120)
    processes = _descendants(process.pid)
    start = time.monotonic()
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=30)
    assert time.monotonic() - start < 5.0, stderr
    assert process.returncode == 143, stderr
    assert "previous output is unchanged" in stderr and "Traceback" not in stderr, stderr
    assert (out / "report.md").read_text() == "the previous good run"
    _wait_for(lambda: not [p for p in processes if _alive(p)], timeout=10)


def _command(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().decode(errors="replace")
    except OSError:
        return ""


def _descendants(pid: int) -> list[int]:
    found, todo = [], [pid]
    while todo:
        children = _children(todo.pop())
        found += children
        todo += children
    return found
