"""The one episode runner of every closed loop in :mod:`sdn_drake.diagrams`.

:func:`run_episode` advances a built diagram's ``Simulator`` one control period at a time and
samples, at every t_k = k period, what a row of
:class:`~sdn_drake.demonstrations.Demonstrations` holds: the state (and, where there is a
camera, the image) at t_k, and the action and mode the controller applied over [t_k, t_k+1).
A sampled controller's output read after ``AdvanceTo(t_k+1)`` is the value held over
[t_k, t_k+1) (the update at t_k+1 runs at the start of the next step), so the action of row k
is read one period after its state. :class:`EpisodeProbes` says where in the diagram's context
each of them is read; the pendulum, the inspection arm, the suitcase scene and any plant from a
model file each give theirs.
"""

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from tqdm import tqdm


@dataclass
class EpisodeProbes:
    """Where :func:`run_episode` reads a loop's samples (each a function of nothing, reading
    the simulator's live context).

    ``state``: the plant's state at t_k ([q, v], rad and rad/s; m and m/s for prismatic
    joints); ``action``: the controller's action output; ``mode``: its mode output (a whole
    number as a float); ``image``: the camera's colour image at t_k as (H, W, 3) uint8, or
    None for no images; ``extras``: further scalars at t_k by name (the suitcase's lid angle,
    rad), never fed to the controller.
    """

    state: Callable[[], np.ndarray]
    action: Callable[[], np.ndarray]
    mode: Callable[[], np.ndarray]
    image: Callable[[], np.ndarray] | None = None
    extras: dict[str, Callable[[], float]] = field(default_factory=dict)


@dataclass
class SampledEpisode:
    """One episode sampled every control period: row k is the state (image, extras) at t_k and
    the action and mode applied over [t_k, t_k+1). ``sim_seconds`` and ``render_seconds`` are
    the wall time (s) spent simulating and rendering."""

    states: np.ndarray                   # (T, 2n)
    actions: np.ndarray                  # (T, m)
    modes: np.ndarray                    # (T,) int
    images: np.ndarray | None            # (T, H, W, 3) uint8, or None
    extras: dict[str, np.ndarray]        # name -> (T,)
    sim_seconds: float
    render_seconds: float

    def __len__(self) -> int:
        return len(self.actions)


def run_episode(simulator, probes: EpisodeProbes, period: float, num_frames: int,
                stop_after_switches: int | None = None,
                progress: str | None = None) -> SampledEpisode:
    """Initialises ``simulator`` from its context as the caller set it (time 0, the initial
    state) and samples ``num_frames`` (at least 1) control periods of ``period`` s with
    ``probes``; with ``stop_after_switches`` it stops once the mode has changed that many times
    (the episode is then shorter). ``progress`` names a progress bar over the frames (None:
    none)."""
    if int(num_frames) != num_frames or num_frames < 1:
        raise ValueError(f"an episode needs a whole number of at least one control period, "
                         f"got {num_frames}")
    simulator.Initialize()
    states, actions, modes, images = [], [], [], []
    extras = {name: [] for name in probes.extras}
    sim_s = render_s = 0.0
    switches = 0
    total = num_frames if stop_after_switches is None else None
    with tqdm(total=total, desc=progress, disable=progress is None, leave=False,
              unit="frame") as bar:
        for k in range(num_frames + 1):
            start = time.perf_counter()
            simulator.AdvanceTo(k * period)
            sim_s += time.perf_counter() - start
            if k > 0:   # the outputs now hold what was applied over [t_k-1, t_k)
                actions.append(np.array(probes.action(), dtype=float))
                modes.append(int(round(float(probes.mode()[0]))))
                bar.update()
                switches += len(modes) > 1 and modes[-1] != modes[-2]
                if stop_after_switches is not None and switches >= stop_after_switches:
                    break
            if k == num_frames:
                break
            states.append(np.array(probes.state(), dtype=float))
            for name, read in probes.extras.items():
                extras[name].append(float(read()))
            if probes.image is not None:
                start = time.perf_counter()
                images.append(probes.image())
                render_s += time.perf_counter() - start
    count = len(actions)
    return SampledEpisode(np.array(states[:count]), np.array(actions), np.array(modes, int),
                          np.array(images[:count]) if probes.image is not None else None,
                          {name: np.array(v[:count]) for name, v in extras.items()},
                          sim_s, render_s)


def camera_image(camera, context) -> Callable[[], np.ndarray]:
    """An :class:`EpisodeProbes` ``image``: ``camera``'s (an RgbdSensor's) colour image in the
    root ``context``, as (H, W, 3) uint8."""
    camera_context = camera.GetMyContextFromRoot(context)
    port = camera.color_image_output_port()
    return lambda: np.array(port.Eval(camera_context).data[:, :, :3], dtype=np.uint8)


def output(system, name: str, context) -> Callable[[], np.ndarray]:
    """An :class:`EpisodeProbes` reader of ``system``'s output port ``name`` in the root
    ``context``."""
    system_context = system.GetMyContextFromRoot(context)
    port = system.GetOutputPort(name)
    return lambda: port.Eval(system_context)
