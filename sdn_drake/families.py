"""The law families a mode can own, and reading one from a family file or a checkpoint.

- :class:`~sdn_drake.laws.PidLawFamily`: a PID law per joint (fully actuated), gains, reference
  and noise learned or fixed; the default of a family file.
- :class:`~sdn_drake.linear_laws.LinearLawFamily` (``law: linear`` in the file): a law linear
  in its weights over named features of the state: full-state feedback (an LQR), feedforward,
  and the terms of underactuated control (collocated partial feedback linearisation, energy
  shaping) computed from the plant's model; m actuators, fewer than the joints allowed.

Both give the rest of the package the same interface: ``num_joints`` (n, the state is
``[q, v]``, 2n), ``num_actions`` (m), the packed parameters of a mode (``num_learned``,
``unpack``, ``pack``, ``learned``), ``law_inputs`` (what the law reads besides the state,
computed once per demonstration set), ``action``/``action_mean``/``saturate`` (numpy),
``batch_log_likelihood_torch`` (training) and ``limit_vector``, ``wrap_mask``, ``dt``.
"""

from sdn_drake.config import config_from_dict, config_from_yaml, read_config_text
from sdn_drake.laws import PidLawFamily
from sdn_drake.linear_laws import LAW_KIND, LinearLawFamily


class StartError(ValueError):
    """A family whose laws no label-free start can give from these demonstrations (see
    :mod:`sdn_drake.models.initialisation`); here, without torch, so that the command line
    can name it as a user error."""

LawFamily = PidLawFamily | LinearLawFamily
FAMILY_HELP = ("a law family as YAML: PidLawFamily fields (a PID law per joint), or "
               "'law: linear' and LinearLawFamily fields (a law linear in its weights over "
               "named features)")


def family_class(data) -> type:
    """The family class a mapping of fields describes (``law: linear`` or not)."""
    return LinearLawFamily if isinstance(data, dict) and data.get("law") == LAW_KIND \
        else PidLawFamily


def family_from_dict(data, source: str) -> LawFamily:
    """A family from a mapping of its fields (a checkpoint's, say); ConfigError naming
    ``source`` and the field."""
    return config_from_dict(family_class(data), data, source)


def load_family(path) -> LawFamily:
    """Reads a family file (YAML); ConfigError naming the file and the field."""
    import yaml

    text = read_config_text(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        data = None         # config_from_yaml names the parse error
    return config_from_yaml(family_class(data), text, str(path))
