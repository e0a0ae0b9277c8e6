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


def pytest_collection_modifyitems(config, items):
    """With pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``): each test module is
    one group, so its module-scoped fixtures run once; the modules that read the shared
    pendulum run (``quick_pendulum_run``) are one group, so that run is made once."""
    shared = {item.module.__name__ for item in items
              if "quick_pendulum_run" in getattr(item, "fixturenames", ())}
    for item in items:
        module = item.module.__name__
        item.add_marker(pytest.mark.xdist_group(
            "quick_pendulum_run" if module in shared else module))
