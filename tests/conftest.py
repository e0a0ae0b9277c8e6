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


def _fixture_scopes(item) -> dict:
    """The scope of every fixture ``item`` uses, directly or through other fixtures."""
    info = getattr(item, "_fixtureinfo", None)
    return {name: definitions[-1].scope
            for name, definitions in (info.name2fixturedefs.items() if info else ())}


def pytest_collection_modifyitems(config, items):
    """With pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``), tests that share an
    expensive fixture run on one worker, so that it is made once: the tests that read the
    shared pendulum run (``quick_pendulum_run``) are one group, with the tests of their
    modules that use a module-scoped fixture; the tests of any other module that use one of
    its module-scoped fixtures are one group; every other test is free to run on either
    worker (the notebooks, say, each on its own)."""
    scopes = {item: _fixture_scopes(item) for item in items}
    with_shared_run = {item.module.__name__ for item in items
                       if "quick_pendulum_run" in scopes[item]}
    for item in items:
        module = item.module.__name__
        if "quick_pendulum_run" in scopes[item]:
            group = "quick_pendulum_run"
        elif "module" in scopes[item].values():
            group = "quick_pendulum_run" if module in with_shared_run else module
        else:
            group = item.nodeid
        item.add_marker(pytest.mark.xdist_group(group))
