"""A textbook baseline for the SDN: a mixture of linear experts fitted by EM.

The model has the SDN's structure, a switch and then one PID law per mode, but a textbook
form and fit (Jordan and Jacobs' mixture of experts):

- **Gate**: ``g(x) = softmax(W phi(x) + b)``, a log-linear map of the SDN's own encoder input
  (:mod:`sdn_drake.features`: the standardised state features, ``[cos q, sin q, v]`` for the
  pendulum) and, with ``quadratic_gate``, of their pairwise products. The products matter on
  the pendulum: the teacher switches pump and spin on the energy, which is quadratic in the
  speed, so no linear gate on these features can separate them.
- **Experts**: mode k is a law of the :class:`~sdn_drake.laws.PidLawFamily` with its own packed
  parameters (gains and noise), observed through the SDN's censored likelihood: a saturated
  action is the probability of the unclipped action lying beyond the limit
  (:func:`~sdn_drake.laws.censored_normal_log_prob`).

EM (a generalised EM: each M-step increases its objective without necessarily maximising it):

- E-step: responsibilities ``r_nk`` proportional to ``g_k(x_n) p(u_n | law k, x_n)``.
- M-step, experts: ``expert_steps`` L-BFGS iterations (strong Wolfe line search) on
  ``sum_n r_nk log p(u_n | law k)``. Censoring makes this a weighted Tobit regression, which
  has no closed form.
- M-step, gate: ``gate_steps`` L-BFGS iterations on the weighted multinomial logistic
  regression ``sum_n sum_k r_nk log g_k(x_n) - N gate_l2 / 2 ||W||^2``. The L2 term keeps the
  weights finite: responsibilities become nearly one-hot with small action noise, and with no
  penalty the gate would sharpen forever without converging.

The fit stops when the penalised mean log-likelihood (nats per sample) rises by less than
``tolerance`` in one iteration, or after ``iterations``. The start is the SDN's own label-free
start (:mod:`sdn_drake.models.initialisation`: local least-squares fits, picked greedily) and a
uniform gate, so that a comparison with the SDN compares the two fits, not two starts. The
teacher's mode labels are never read.

The fitted model is returned as a :class:`~sdn_drake.models.networks.SwitchingDensityNetwork`
whose encoder is the gate (a :class:`~sdn_drake.features.StateEncoderSpec` with no hidden
layer) and whose bias-free layer holds the experts' parameters. It therefore saves as an SDN
checkpoint, and :class:`~sdn_drake.policy.Policy` and
:class:`~sdn_drake.systems.SdnController` run it as they run an SDN: the argmax of the gate
picks the expert whose law acts.
"""

import dataclasses
import math
import time
from dataclasses import dataclass

import torch

from sdn_drake.checks import Checked, at_least, non_negative, positive
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.features import StateEncoderSpec
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.initialisation import (LawSamples, check_settings,
                                             initial_mode_parameters)
from sdn_drake.models.networks import SwitchingDensityNetwork, table_log_likelihoods
from sdn_drake.models.training import TrainingData, mean_negative_log_likelihood


@dataclass
class MixtureOfExpertsConfig(Checked):
    """Hyper-parameters of the mixture of experts and its EM fit.

    Attributes:
        num_modes: K, the number of experts.
        iterations: most EM iterations.
        tolerance: stop when an iteration raises the penalised mean log-likelihood by less
            than this (nats per sample).
        expert_steps: L-BFGS iterations of the experts' M-step, per EM iteration.
        gate_steps: L-BFGS iterations of the gate's M-step, per EM iteration.
        gate_l2: weight of ``||W||^2 / 2`` per sample in the gate's M-step (the bias is not
            penalised); >= 0.
        quadratic_gate: the gate reads the pairwise products of the standardised features as
            well as the features (a quadratic log-linear gate); else the features only.
        censored: fit with the censored likelihood (saturated actions are censored
            observations); false treats every action as a Gaussian observation of the
            unclipped law, the ablation that shows what censoring is for.
        init, init_gain_std, init_noise, init_neighbours, init_candidates: the start of the
            experts, as :class:`~sdn_drake.models.training.SdnConfig`'s fields of those names
            (see :mod:`sdn_drake.models.initialisation`).
    """

    num_modes: int = 3
    iterations: int = 300
    tolerance: float = 1e-7
    expert_steps: int = 10
    gate_steps: int = 10
    gate_l2: float = 1e-5
    quadratic_gate: bool = True
    censored: bool = True
    init: str = "auto"
    init_gain_std: float = 1.0
    init_noise: float = 0.5
    init_neighbours: int = 200
    init_candidates: int = 24

    def validate(self):
        at_least(self, 1, "num_modes", "iterations", "expert_steps", "gate_steps")
        positive(self, "tolerance")
        non_negative(self, "gate_l2")
        check_settings(self)

    def gate_spec(self) -> StateEncoderSpec:
        """The encoder spec of the gate: log-linear (no hidden layer), quadratic or not."""
        return StateEncoderSpec(hidden=[], quadratic=self.quadratic_gate)


def _lbfgs(parameters, loss, steps: int):
    """Runs ``steps`` L-BFGS iterations (strong Wolfe line search) on ``loss()``."""
    optimiser = torch.optim.LBFGS(parameters, max_iter=steps, line_search_fn="strong_wolfe")

    def closure():
        optimiser.zero_grad()
        value = loss()
        value.backward()
        return value

    optimiser.step(closure)


def fit_mixture_of_experts(demos: Demonstrations, family: PidLawFamily,
                           config: MixtureOfExpertsConfig | None = None, seed: int = 0):
    """Fits a mixture of linear experts to demonstrations by EM (see the module docstring).

    Args:
        demos: the demonstrations (states and actions; the gate reads the states).
        family: the PID law family of every expert.
        config: a MixtureOfExpertsConfig (default: MixtureOfExpertsConfig()).
        seed: draws the start (the anchors of the local fits); one seed is one restart.
    Returns:
        (model, history): the fit as a SwitchingDensityNetwork in eval mode (gate as its
        encoder, experts as its bias-free layer), and per-iteration lists ``nll`` (mean
        negative log marginal likelihood under the likelihood fitted, nats per sample) and
        ``objective`` (the penalised mean log-likelihood EM raises), ``iterations``,
        ``converged`` (the tolerance was met), ``seconds`` (the EM iterations, not the start:
        the same convention as the SDN's training seconds) and ``final_nll`` (the censored
        marginal NLL, :func:`~sdn_drake.models.training.mean_negative_log_likelihood`: the
        restart score, as for the SDN).
    """
    config = MixtureOfExpertsConfig() if config is None else config
    generator = torch.Generator().manual_seed(seed)
    spec = config.gate_spec()
    data = TrainingData(demos, family, spec)
    k = config.num_modes
    model = SwitchingDensityNetwork(spec, family, k)
    model.encoder.fit_normalisation(data.states)
    gate = model.encoder.net[0]
    experts = model.mode_parameters.weight            # (P, K): column k is expert k
    with torch.no_grad():
        gate.weight.zero_()
        gate.bias.zero_()
        # The start rounded to float32: LAPACK's least squares (in the local fits) differ
        # between processes in the last bits, and EM, which converges slowly along the gate's
        # flat directions, would carry those differences into the 5th digit of the fit.
        experts.copy_(initial_mode_parameters(LawSamples(family, data.states, data.actions), k,
                                              config, generator).T.float().double())
    likelihood_family = family if config.censored else dataclasses.replace(
        family, action_limit=None, action_limits=[])
    features = model.encoder.features(data.states).detach()
    num = len(data)

    def gate_log_weights():
        return torch.log_softmax(gate(features), -1)

    def expert_log_likelihoods():
        return table_log_likelihoods(likelihood_family, experts.T, data.states, data.actions,
                                     data.law_inputs)

    def penalty():
        return 0.5 * config.gate_l2 * (gate.weight ** 2).sum()

    history = {"nll": [], "objective": []}
    previous, converged = -math.inf, False
    start = time.perf_counter()
    for _ in range(config.iterations):
        with torch.no_grad():                                    # E-step
            joint = gate_log_weights() + expert_log_likelihoods()
            marginal = float(torch.logsumexp(joint, -1).mean())
            objective = marginal - float(penalty())
            responsibilities = torch.softmax(joint, -1)
        history["nll"].append(-marginal)
        history["objective"].append(objective)
        if objective - previous < config.tolerance:
            converged = True
            break
        previous = objective
        _lbfgs([experts], lambda: -(responsibilities * expert_log_likelihoods()).sum() / num,
               config.expert_steps)
        _lbfgs(list(gate.parameters()),
               lambda: -(responsibilities * gate_log_weights()).sum() / num + penalty(),
               config.gate_steps)
    history["seconds"] = time.perf_counter() - start
    history["iterations"] = len(history["nll"])
    history["converged"] = converged
    model.eval()
    history["final_nll"] = mean_negative_log_likelihood(model, data)
    return model, history
