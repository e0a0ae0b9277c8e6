"""Plant model files: SDF/URDF paths and ``package://`` URLs parsed into a MultibodyPlant.

``package://sdn_drake/`` resolves to the project's shipped assets and ``package://drake/`` to
Drake's own models (the acrobot, the cart-pole, the pendulum are in the wheel). This module sits
below the law families (whose plant terms read a model) and the diagram builders.
"""

from pathlib import Path

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

ASSETS = Path(__file__).resolve().parent / "assets"


class PlantModelError(ValueError):
    """A model file that cannot be used as the plant a law family needs, with the reason."""


def parser_for(plant: MultibodyPlant) -> Parser:
    """A Parser for ``plant`` that resolves ``package://sdn_drake/`` to the shipped assets."""
    parser = Parser(plant)
    if not parser.package_map().Contains("sdn_drake"):
        parser.package_map().Add("sdn_drake", str(ASSETS))
    return parser


def add_model(plant: MultibodyPlant, model) -> None:
    """Parses ``model`` (a file path or a ``package://`` URL) into ``plant``."""
    parser = parser_for(plant)
    text = str(model)
    try:
        if text.startswith("package://"):
            parser.AddModels(url=text)
        else:
            path = Path(text)
            if not path.is_file():
                raise PlantModelError(f"{model}: no such model file")
            parser.AddModels(str(path))
    except RuntimeError as err:
        raise PlantModelError(f"{model}: Drake cannot parse it ({str(err).splitlines()[0]})") \
            from err


def continuous_plant(model) -> MultibodyPlant:
    """A finalised continuous-time (double) MultibodyPlant of ``model``."""
    plant = MultibodyPlant(0.0)
    add_model(plant, model)
    plant.Finalize()
    return plant
