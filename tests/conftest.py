import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def quick_pendulum_run(tmp_path_factory):
    """One quick pendulum pipeline run shared by the tests that read its outputs."""
    from sdn_drake.tasks.execution import ExecutionConfig
    from sdn_drake.tasks.pendulum import PendulumPipelineConfig, run_pendulum_pipeline

    out = tmp_path_factory.mktemp("pendulum") / "run"
    metrics = run_pendulum_pipeline(
        out, PendulumPipelineConfig.quick(execution=ExecutionConfig(workers=1)), progress=False)
    return out, metrics
