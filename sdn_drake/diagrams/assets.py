"""The project's robot and scene descriptions, loaded by ``package://sdn_drake/...`` URLs."""

from pydrake.multibody.plant import MultibodyPlant

from sdn_drake.model_files import ASSETS, parser_for

__all__ = ["ASSETS", "ARM_URL", "parser_for", "load_arm"]
ARM_URL = "package://sdn_drake/pr2_style_arm.sdf"


def load_arm(plant: MultibodyPlant):
    """Adds the PR2-style arm (torso lift and 7 arm joints, welded to the world) to ``plant``
    and returns its model instance."""
    return parser_for(plant).AddModels(url=ARM_URL)[0]
