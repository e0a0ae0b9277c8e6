"""``sdn-drake analyse`` and the pipeline's stability stage: analyse a pendulum SDN checkpoint
and write stability.json, stability.md and its figures; or (``--plant``) any SDN checkpoint's
modes on the plant of a model file."""

from pathlib import Path

from sdn_drake.analysis.pendulum import analyse_pendulum_checkpoint
from sdn_drake.analysis.plant_modes import analyse_plant_modes
from sdn_drake.files import atomic_output_dir, write_json, write_text
from sdn_drake.policy import Policy
from sdn_drake.systems.learned import as_policy
from sdn_drake.tasks import reports
from sdn_drake.viz import figures


def analyse_and_write(policy: Policy, out_dir: Path, checkpoint_name: str | None = None,
                      **analysis_options) -> dict:
    """Analyses ``policy`` and writes the report files into the new folder ``out_dir``."""
    result = analyse_pendulum_checkpoint(policy, **analysis_options)
    if checkpoint_name is not None:
        result["checkpoint"] = checkpoint_name
    out_dir = Path(out_dir)
    out_dir.mkdir(exist_ok=True)
    write_json(out_dir / "stability.json", result)
    write_text(out_dir / "stability.md", reports.stability_report(result))
    figures.certified_regions_figure(out_dir / "certified_regions.png", result, policy)
    figures.eigenvalue_figure(out_dir / "eigenvalues.png", result)
    return result


def analyse_to_folder(checkpoint, out, force: bool = False, **analysis_options) -> dict:
    """The analysis of one checkpoint, written atomically to ``out`` (which must not hold the
    checkpoint itself)."""
    policy = as_policy(checkpoint)
    with atomic_output_dir(out, inputs=[policy.path], force=force) as work:
        return analyse_and_write(policy, work, **analysis_options)


def stability_summary(stability: dict) -> dict:
    """The per-mode verdicts and composition numbers that the pipeline report quotes."""
    modes = []
    for m in stability["modes"]:
        modes.append({"mode": m["mode"], "energy": m["energy"]["effect"],
                      "equilibria": {e["name"]: e["verdict"] for e in m["equilibria"]},
                      "certified": None if m["certificate"] is None else {
                          "equilibrium": m["certificate"]["equilibrium"],
                          "area": m["certificate"]["area"],
                          "boundary_converged": m["certificate"]["check"]}})
    whole = stability.get("whole_controller")
    if whole is not None:
        whole = {k: v for k, v in whole.items() if k != "balance"} | {"balance": {
            k: v for k, v in whole["balance"].items() if k != "boundary"}}
    return {"modes": modes, "sequential_composition": stability["sequential_composition"],
            "whole_controller": whole, "file": "stability/stability.json"}


def analyse_plant_to_folder(checkpoint, plant, out, force: bool = False) -> dict:
    """Every mode of any SDN checkpoint held fixed on the plant of the model file ``plant``
    (:func:`~sdn_drake.analysis.plant_modes.analyse_plant_modes`: equilibria, Linearize,
    verdict, region of attraction), written atomically to ``out``: stability.json and
    stability.md."""
    policy = as_policy(checkpoint)
    inputs = [policy.path] + ([Path(plant)] if Path(str(plant)).exists() else [])
    with atomic_output_dir(out, inputs=inputs, force=force) as work:
        result = analyse_plant_modes(plant, policy)
        result["checkpoint"] = str(policy.path)
        write_json(work / "stability.json", result)
        write_text(work / "stability.md",
                   reports.plant_stability_report(result, policy.num_joints))
        return result
