"""The project's robot and scene descriptions, loaded by ``package://sdn_drake/...`` URLs."""

from pathlib import Path

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

ASSETS = Path(__file__).resolve().parents[1] / "assets"
ARM_URL = "package://sdn_drake/pr2_style_arm.sdf"


def parser_for(plant: MultibodyPlant) -> Parser:
    """A Parser for ``plant`` that resolves ``package://sdn_drake/`` to the shipped assets."""
    parser = Parser(plant)
    if not parser.package_map().Contains("sdn_drake"):
        parser.package_map().Add("sdn_drake", str(ASSETS))
    return parser


def load_arm(plant: MultibodyPlant):
    """Adds the PR2-style arm (torso lift and 7 arm joints, welded to the world) to ``plant``
    and returns its model instance."""
    return parser_for(plant).AddModels(url=ARM_URL)[0]
