"""A Ray cluster on this machine, for tests and benchmarks: a head node and worker nodes, each
its own ``ray start --block`` process (its own raylet), on 127.0.0.1 only.

Use it as a context manager; it stops every process it started when the block ends, also on
an exception or Ctrl-C::

    with LocalRayCluster(worker_nodes=1) as cluster:
        run_jobs(function, jobs, ExecutionConfig(executor="ray", ray_address=cluster.address))

Needs the ``ray`` extra (``pip install sdn-drake[ray]``). The nodes authenticate with a token
(Ray's default): ``RAY_AUTH_TOKEN`` from the environment, or a random one that this process
then keeps in its environment (so that its drivers connect with it; nothing is written under
``~/.ray``). Stopping never uses ``ray stop``, which would end every Ray process of this user
on the machine, other clusters' too: only the processes of this cluster, found by its own
temporary folder, are ended.
"""

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_STARTED = "Ray runtime started"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _processes_using(folder: str) -> list[int]:
    """PIDs (other than this one) whose command line names ``folder``: this cluster's
    processes (every Ray process of a node is started with its session folder)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                command = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if folder.encode() in command:
                found.append(int(entry.name))
    return found


class LocalRayCluster:
    """A head node and ``worker_nodes`` worker nodes of ``cpus_per_node`` CPUs each; the head
    has ``head_cpus`` (default ``cpus_per_node``; 0: it only coordinates)."""

    def __init__(self, worker_nodes: int = 1, cpus_per_node: int = 1,
                 head_cpus: int | None = None, start_timeout: float = 60.0):
        self.worker_nodes = worker_nodes
        self.cpus_per_node = cpus_per_node
        self.head_cpus = cpus_per_node if head_cpus is None else head_cpus
        self.start_timeout = start_timeout
        self.address: str | None = None
        self._nodes: list[tuple[subprocess.Popen, Path]] = []
        self._folder: str | None = None

    def __enter__(self) -> "LocalRayCluster":
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc):
        self.stop()

    def start(self):
        """Starts the head, then the worker nodes, each once it reports that it runs."""
        os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(16))
        self._folder = tempfile.mkdtemp(prefix="sdn-ray-")   # short: Ray's socket paths
        port = _free_port()
        self.address = f"127.0.0.1:{port}"
        self._start_node(["--head", f"--port={port}", f"--temp-dir={self._folder}",
                          "--include-dashboard=false", f"--dashboard-port={_free_port()}"],
                         self.head_cpus, "head")
        for i in range(self.worker_nodes):
            self._start_node([f"--address={self.address}"], self.cpus_per_node,
                             f"worker{i + 1}")

    def _start_node(self, options: list[str], cpus: int, name: str):
        log = Path(self._folder) / f"{name}.log"
        command = [str(Path(sys.executable).with_name("ray")), "start", "--block",
                   f"--num-cpus={cpus}", "--num-gpus=0",
                   "--node-ip-address=127.0.0.1", "--disable-usage-stats", *options]
        # The drain on SIGTERM (meant for Kubernetes pods) would only delay the stop.
        env = dict(os.environ, RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S="0")
        with open(log, "w") as out:
            process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL, env=env,
                                       start_new_session=True)
        self._nodes.append((process, log))
        deadline = time.monotonic() + self.start_timeout
        while _STARTED not in log.read_text():
            if process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the Ray {name} node did not start ({' '.join(command)}):"
                                   f"\n{log.read_text()[-2000:]}")
            time.sleep(0.2)

    def stop(self):
        """Ends the worker nodes, then the head: SIGTERM to each ``ray start``, SIGKILL to
        what is left of this cluster after 10 s; removes the temporary folder."""
        for process, _ in reversed(self._nodes):
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 10.0
        for process, _ in reversed(self._nodes):
            try:
                process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
        if self._folder is not None:
            while time.monotonic() < deadline and _processes_using(self._folder):
                time.sleep(0.2)
            for pid in _processes_using(self._folder):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            shutil.rmtree(self._folder, ignore_errors=True)
        self._nodes = []
        self._folder = None
        self.address = None
