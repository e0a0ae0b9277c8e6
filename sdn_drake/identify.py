"""``sdn_drake.identify``: identify a hybrid controller from your own demonstrations.

::

    import sdn_drake
    from sdn_drake.families import load_family

    if __name__ == "__main__":      # in a script: the fits' worker processes import it again
        demos = sdn_drake.read_demonstrations("log.csv")       # or .npz, from_drake_logs(...)
        family = load_family("family.yaml")       # a PID family, or law: linear
        result = sdn_drake.identify(demos, family, modes="auto", out="identified",
                                    plant="my_robot.urdf")
        result.num_modes, result.laws, result.policy.act(state)

The command line is ``sdn-drake identify DEMOS --family FAMILY.yaml [--modes K|auto]
[--plant MODEL] --out DIR``.
"""

import dataclasses
import tempfile

from sdn_drake.demonstrations import Demonstrations


def identify(demos: Demonstrations, family, modes="auto", out=None, plant=None,
             config=None, encoder=None, progress: bool = False, force: bool = False,
             verbose: bool = False):
    """Identifies the hybrid controller behind ``demos`` and writes it to ``out``.

    Args:
        demos: the demonstrations.
        family: the law family every mode shares (``load_family("family.yaml")``: a
            :class:`~sdn_drake.laws.PidLawFamily` or a
            :class:`~sdn_drake.linear_laws.LinearLawFamily`).
        modes: "auto" (choose K from the data) or a number of modes.
        out: the output folder (new, or one sdn-drake wrote); None: a new temporary folder.
        plant: the plant's model file (SDF/URDF path or ``package://`` URL): its actuation
            is checked against the family, a linear family's plant terms read it, and every
            mode is analysed on it.
        config: an :class:`~sdn_drake.tasks.identify.IdentifyConfig` (not changed; ``modes``
            overrides its ``modes``).
        encoder: what the switch reads (default a state MLP; an ``ImageEncoderSpec`` for
            camera images).
        progress: progress bars of the fits.
        verbose: print one line per K of the search, and the notes and doubts, to stderr as
            ``sdn-drake identify`` does (the result's ``selection``, ``notes`` and ``doubts``
            hold them either way).
    Returns:
        an :class:`~sdn_drake.tasks.identify.IdentifyResult` (laws, K curve, restarts,
        stability, and the chosen controller as ``policy``).
    """
    # Imported here: the pipeline needs torch, and ``import sdn_drake`` must stay light.
    from sdn_drake.tasks.identify import IdentifyConfig, run_identify

    config = dataclasses.replace(IdentifyConfig() if config is None else config, modes=modes)
    if out is None:
        out = tempfile.mkdtemp(prefix="sdn-drake-identify-")
    return run_identify(demos, family, out, config, plant=plant, encoder=encoder,
                        progress=progress, force=force, verbose=verbose)
