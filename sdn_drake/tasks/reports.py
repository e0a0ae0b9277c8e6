"""Every markdown report, rendered in one place from the pipelines' typed results.

Physical numbers come from the specs (``GYM_PENDULUM``), never retyped here.
"""

from sdn_drake.pendulum import GYM_PENDULUM

PAPER_TABLE_1 = {"teacher": (-0.812, 0.514), "sdn": (-0.857, 0.621), "fc": (-0.850, 0.538)}
PAPER_TABLE_2 = {"sdn": 0.8, "cnn": 1.47, "mdn": 3.95}
GOAL_RECOVERED_DEG = 2.0


def stage_times(timings: dict) -> str:
    """"recording 10 s, training 145 s, ..." from a pipeline's ``{stage}_s`` wall times (s)."""
    return ", ".join(f"{name.removesuffix('_s').replace('_', ' ')} {seconds:.0f} s"
                     for name, seconds in timings.items())


def markdown_table(header: list[str], rows: list[list]) -> str:
    """A Markdown table: one header row, then ``rows`` (cells as text; ``|`` in a cell is
    escaped)."""
    def line(cells):
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"
    return "\n".join([line(header), "|" + "---|" * len(header)] + [line(r) for r in rows])


def footer(m: dict) -> str:
    """The provenance line that ends every report (``m["provenance"]``)."""
    p = m["provenance"]
    return ("\n---\n\nMade by sdn-drake " + f"{p['sdn_drake']} (commit {p['commit'] or 'unknown'}) "
            f"with drake {p['drake']}, torch {p['torch']}, numpy {p['numpy']}, Python "
            f"{p['python']} on {p['processor']}; the full config is in `metrics.json`.\n")


def pendulum_report(result, config) -> str:
    """report.md of the pendulum pipeline, from its PendulumResult and config."""
    m = result.to_dict()
    c = m["controllers"]
    t = m["targets"]
    limit = GYM_PENDULUM.torque_limit
    lines = ["# Pendulum: hybrid controller identification with a switching density network", "",
             f"Made by `sdn-drake pendulum` (seed {config.seed}, {config.num_seeds} SDN restarts, "
             f"{m['demonstrations']['samples']} demonstration pairs, "
             f"{config.eval_episodes} closed-loop episodes of "
             f"{GYM_PENDULUM.episode_steps} steps per controller).", "",
             "## Table 1: mean per-step reward in Drake closed loop", "",
             "| controller | this run | paper |", "|---|---|---|"]
    names = {"teacher": "hybrid controller (teacher)", "sdn": "SDN PID (chosen by likelihood)",
             "fc": "fully connected", "mdn": "mixture density network",
             "moe": "mixture of linear experts, EM (chosen by likelihood)"}
    for key, label in names.items():
        paper = PAPER_TABLE_1.get(key)
        paper_text = f"{paper[0]:.3f} ± {paper[1]:.3f}" if paper else "–"
        lines.append(f"| {label} | {c[key]['mean_reward']:.3f} ± {c[key]['std_reward']:.3f} | "
                     f"{paper_text} |")
    gap = (c["sdn"]["mean_reward"] - c["teacher"]["mean_reward"]) / abs(
        c["teacher"]["mean_reward"]) * 100
    lines += ["", f"The chosen SDN is {abs(gap):.1f}% {'worse' if gap < 0 else 'better'} than "
              f"the teacher (paper: 5.5% worse). ± is the standard deviation over episodes.", "",
              "## Learned laws of the chosen SDN beside the teacher's", "",
              "u = kp·wrap(θ − π) + kd·θ̇ (θ from hanging down, so θ − π is the upright error), "
              f"then saturated at ±{limit:g} N·m; noise is the standard deviation of the demonstrator's "
              "action noise (N·m).", "",
              "| learned mode | matched teacher mode | kp | kd | noise | teacher kp | teacher kd "
              "| teacher noise |", "|---|---|---|---|---|---|---|---|"]
    for r in m["learned_modes"]:
        lines.append(f"| {r['mode']} | {r['teacher_mode']} | {r['kp']:.3f} | {r['kd']:.3f} | "
                     f"{r['noise']:.3f} | {r['teacher_kp']} | {r['teacher_kd']} | "
                     f"{r['teacher_noise']:.3f} |")
    restart_episodes = min(config.restart_eval_episodes, config.eval_episodes)
    lines += ["", "## Every restart", "",
              f"Mean reward over the first {restart_episodes} of the evaluation episodes (the "
              f"teacher's over the same: {t['teacher_restart_reward']:.3f}).", "",
              "| seed | mean reward | mode agreement | gain error | training NLL | seconds | "
              "chosen |", "|---|---|---|---|---|---|---|"]
    for r in m["sdn_seeds"]:
        lines.append(f"| {r['seed']} | {r['mean_reward']:.3f} | {r['mode_agreement']:.3f} | "
                     f"{r['gain_rel_error']:.3f} | {r['training_nll']:.4f} | "
                     f"{r['training_seconds']:.1f} | {'yes' if r['chosen'] else ''} |")
    lines += ["", "Mode agreement is over the demonstration states after the best permutation of "
              "mode indices; gain error is the largest over matched modes of "
              "‖K_learned − K_teacher‖ / ‖K_teacher‖ with K = [kp, kd]. The teacher's modes are "
              "used for these columns only, never in training or in choosing the restart.", ""]
    lines += mixture_of_experts_lines(m, config)
    lines += ["## Targets", "",
              f"- teacher at least as good as the paper's (−0.812): "
              f"{'met' if t['teacher_at_least_paper'] else 'NOT met'} "
              f"({c['teacher']['mean_reward']:.3f})",
              f"- restarts within 3% of the teacher's reward (same episodes), agreement ≥ 95% and gain error ≤ 10%:"
              f" {t['seeds_meeting_all']} of {t['seeds_total']} (target: 9 of 10); within 3% "
              f"reward alone: {t['seeds_within_3pct_reward']}",
              f"- chosen SDN beats the FC baseline: {'yes' if t['chosen_sdn_beats_fc'] else 'no'}",
              f"- SDN fits at least as fast as the mixture of experts (EM), seconds per restart: "
              f"{'yes' if m['sdn_vs_moe']['sdn_fits_at_least_as_fast'] else 'no'} "
              f"({m['sdn_vs_moe']['sdn']['seconds_per_restart']:.1f} s vs "
              f"{m['sdn_vs_moe']['moe']['seconds_per_restart']:.1f} s)",
              f"- chosen SDN agrees with the teacher's modes at least as well as the chosen "
              f"mixture of experts: "
              f"{'yes' if m['sdn_vs_moe']['sdn_agrees_at_least_as_well'] else 'no'} "
              f"({m['sdn_vs_moe']['sdn']['mode_agreement']:.2%} vs "
              f"{m['sdn_vs_moe']['moe']['mode_agreement']:.2%})",
              "", "## How the problem was set up, and why", "",
              f"- **Teacher.** pump u = +{config.teacher.pump_kd:g} θ̇, spin u = "
              f"−{config.teacher.spin_kd:g} θ̇, balance u = {config.teacher.balance_kp:g} e "
              f"{config.teacher.balance_kd:+g} θ̇, balance used within "
              f"{config.teacher.balance_angle:g} rad of upright *where the balance law does not "
              "saturate*, else pump "
              "below the upright energy and spin above it. The spin gain is small so spin rarely "
              "saturates; balance is never saturated by construction; pump saturates at high "
              "speed but not around every swing's turning points. Every law's gains are visible "
              "in the data (saturated fractions per mode: "
              + ", ".join(f"{k} {v:.0%}" for k, v in
                          m["demonstrations"]["saturated_fraction"].items()) + ").",
              f"- **Demonstrations.** {m['demonstrations']['episodes']} episodes of "
              f"{config.demo_episode_steps} steps from angles uniform on the circle and speeds in "
              f"±{config.demo_start_speed} rad/s, with {config.action_noise} N·m Gaussian action "
              "noise (persistent excitation: 10 s episodes from gymnasium's start states would be "
              "89% balancing at rest, where the data say nothing about the gains). Mode "
              "fractions: " + ", ".join(f"{k} {v:.0%}" for k, v in
                                        m["demonstrations"]["mode_fractions"].items()) + ".",
              "- **Likelihood.** Saturated actions are censored observations "
              f"(log Φ((μ − {limit:g})/σ)), so saturated samples keep a gradient.",
              f"- **Switch.** Gumbel-softmax, temperature {config.sdn.temperature.start} → "
              f"{config.sdn.temperature.end} over {config.sdn.epochs} epochs, relaxation "
              f"'{config.sdn.relaxation}' (the soft switch blends the modes' likelihoods, "
              "not their parameters), batch cross-entropy regulariser weight "
              f"{config.sdn.regulariser_weight}.",
              "- **Restart choice.** The restart with the lowest marginal negative "
              "log-likelihood of the demonstrations under the softmax switch "
              "(−log Σₖ pₖ p(u | law k); no labels).", "",
              "## Stability of every learned mode (Drake)", "",
              "From `stability/stability.md` (also `sdn-drake analyse sdn.npz --out DIR`): each "
              "mode's law held fixed in closed loop, equilibria by Drake's MathematicalProgram, "
              "`Linearize`, and `RegionOfAttraction` certificates.", "",
              "| mode | matched teacher mode | energy | equilibria | certificate (area rad²/s, "
              "boundary states converging: continuous / 20 Hz) |", "|---|---|---|---|---|"]
    for s_mode, row in zip(m["stability"]["modes"], m["learned_modes"]):
        eq = ", ".join(f"{k}: {v}" for k, v in s_mode["equilibria"].items()) or "none"
        c = s_mode["certified"]
        cert = "–" if c is None else (
            f"{c['equilibrium']}, {c['area']:.2f}, "
            f"{c['boundary_converged']['converged_continuous']:.0%} / "
            f"{c['boundary_converged']['converged_sampled_20hz']:.0%}")
        lines.append(f"| {s_mode['mode']} | {row['teacher_mode']} | {s_mode['energy']} | {eq} | "
                     f"{cert} |")
    sc = m["stability"]["sequential_composition"]
    if sc is None:
        lines += ["", "No mode has a certified upright equilibrium: no balance funnel."]
    else:
        def pct(x):
            return "–" if x is None else f"{x:.0%}"
        lines += ["", f"Sequential composition: {pct(sc['grid_balance_inside'])} "
                  "of the grid states where the SDN picks balance lie inside the balance "
                  f"certificate; over {sc['swing_up_episodes']} SDN swing-ups, "
                  f"{pct(sc['switches_inside'])} of the "
                  f"{sc['switches_into_balance']} switches into balance land inside it, "
                  f"{pct(sc['switches_reaching'])} reach it before leaving balance, and "
                  f"{pct(sc['episodes_balanced'])} of episodes end balanced."]
    lines += whole_controller_lines(m["stability"].get("whole_controller"))
    lines += ["",
              "## Figures", "",
              "- `controller_response.png`: (a) teacher torque over (θ, θ̇), (b) teacher and (c) "
              "SDN mode regions, (d) SDN torque (the paper's Figure 1).",
              "- `training_curves.png`: NLL, regulariser and temperature per epoch.",
              "- `mode_usage.png`: share of demonstration states per learned mode per epoch.",
              "- `stability/certified_regions.png`, `stability/eigenvalues.png`: certificates "
              "over the SDN's mode map; eigenvalues per mode.",
              "- `swing_up.gif`: the SDN swinging up from hanging beside its path over its mode "
              "map; `replay.html`: a Meshcat replay (one self-contained page) of the teacher and "
              "the SDN from the same two start states, the rods coloured by mode.",
              "- `report.html`: this report with every figure and the animation inline.", "",
              "## Time", "",
              stage_times(m["timings"]), ""]
    if config.is_smoke_test():
        lines[2:2] = ["**Quick settings**: a smoke test of every stage. These settings are too small "
                      "to identify the laws; read the numbers below as such.", ""]
    return "\n".join(lines) + footer(m)


def mixture_of_experts_lines(m: dict, config) -> list[str]:
    """The pendulum report's section on the SDN beside the mixture of experts fitted by EM."""
    moe, v = config.moe, m["sdn_vs_moe"]
    gate = ("the standardised features and their pairwise products (a quadratic log-linear gate)"
            if moe.quadratic_gate else "the standardised features (a linear log-linear gate)")
    lines = ["## The SDN beside a mixture of linear experts fitted by EM", "",
             "A textbook baseline with the SDN's structure: one PD law per mode, the same "
             f"{'censored' if moe.censored else 'uncensored (saturation ignored)'} likelihood "
             "and the same label-free start (local least-squares fits), fitted by EM with a "
             f"softmax gate on the SDN's own input features [cos θ, sin θ, θ̇]: {gate}, L2 "
             f"weight {moe.gate_l2:g}. {len(m['moe_seeds'])} restarts, the one with the lowest "
             "marginal NLL chosen, as for the SDN. Seconds are the fit's iterations (the "
             "start excluded for both), one thread per worker process, the two models' "
             "restarts running side by side.", "",
             "| | SDN | mixture of experts (EM) |", "|---|---|---|",
             f"| fit seconds per restart (mean) | {v['sdn']['seconds_per_restart']:.1f} | "
             f"{v['moe']['seconds_per_restart']:.1f} |",
             f"| mode agreement (chosen restart) | {v['sdn']['mode_agreement']:.4f} | "
             f"{v['moe']['mode_agreement']:.4f} |",
             f"| largest gain error (chosen restart) | {v['sdn']['gain_rel_error']:.4f} | "
             f"{v['moe']['gain_rel_error']:.4f} |",
             f"| closed-loop mean reward (chosen restart) | {v['sdn']['mean_reward']:.3f} | "
             f"{v['moe']['mean_reward']:.3f} |", "",
             "| seed | mode agreement | gain error | training NLL | EM iterations | converged | "
             "seconds | chosen |", "|---|---|---|---|---|---|---|---|"]
    for r in m["moe_seeds"]:
        lines.append(f"| {r['seed']} | {r['mode_agreement']:.3f} | {r['gain_rel_error']:.4f} | "
                     f"{r['training_nll']:.4f} | {r['iterations']} | "
                     f"{'yes' if r['converged'] else 'no'} | {r['training_seconds']:.1f} | "
                     f"{'yes' if r['chosen'] else ''} |")
    return lines + [""]


def inspection_report(result, config) -> str:
    """report.md of the inspection pipeline, from its InspectionResult and config."""
    m = result.to_dict()
    r = m["rmse_deg"]
    lines = ["# Inspection: identifying reaching goals from images", "",
             f"Made by `sdn-drake inspection` (seed {config.seed}, {config.num_seeds} SDN "
             f"restarts, {m['data']['frames']} frames of {m['data']['image_size']}×"
             f"{m['data']['image_size']} RGB rendered by Drake's VTK engine at "
             f"{m['data']['render_fps']:.0f} frames/s; first half for training, second for "
             "testing, split in time).", "",
             "## Table 2: per-frame goal RMSE on the test half (degrees)", "",
             "| model | this run | paper |", "|---|---|---|"]
    for key in ("sdn", "cnn", "mdn"):
        lines.append(f"| {key.upper()} | {r[key]:.3f} | {PAPER_TABLE_2[key]} |")
    cl = m["closed_loop"]
    lines += ["", f"Goals recovered by the chosen SDN (within {GOAL_RECOVERED_DEG}° of a distinct "
              f"true goal): {m['goals_recovered']} of {m['num_goals']}; restarts recovering all: "
              f"{m['seeds_recovering_all_goals']} of {len(m['sdn_seeds'])}.", "",
              "| seed | RMSE (deg) | goals recovered | training NLL | seconds | chosen |",
              "|---|---|---|---|---|---|"]
    for s in m["sdn_seeds"]:
        lines.append(f"| {s['seed']} | {s['rmse_deg']:.3f} | {s['goals_recovered']} | "
                     f"{s['training_nll']:.4f} | {s['training_seconds']:.0f} | "
                     f"{'yes' if s['chosen'] else ''} |")
    lines += ["", "## Closed loop from images", "",
              f"The arm driven only by `SdnController` (camera image + joint state) for "
              f"{cl['frames']} frames ({cl['tours_simulated']} tours' worth) reached "
              f"{cl['goals_reached_in_order']} goals of the tour in order (tolerance "
              f"{cl['tolerance']} rad on every joint); goals reached in sequence: "
              f"{cl['reached_sequence']}.", "",
              "## Per-goal stability (Drake)", "",
              "Each learned goal's closed loop (arm with gravity, Drake's InverseDynamics, the PD "
              "law) linearised with `Linearize` at (goal, 0): "
              + "; ".join(f"mode {g['mode']}: {g['verdict']} (largest real part "
                          f"{g['max_real_eigenvalue']:.3f} 1/s)" for g in m["goal_stability"])
              + ".", "",
              "Certificates: " + "; ".join(f"mode {c['mode']}: {c['verdict']}"
                                           for c in m["goal_certificates"])
              + (f". {m['goal_certificates'][0]['statement']}." if m["goal_certificates"] else ""),
              "",
              "## Figures", "",
              "- `switching_sequence.png`: SDN switch probabilities and MDN mixture weights along "
              "the test sequence, with the teacher's goal (the paper's Figure 5).",
              "- `goals_in_image.png`: identified goals projected into the camera (Figure 4).",
              "- `rollouts_in_image.png`: PD rollouts towards predicted goals (Figure 6).",
              "- `camera.gif`: test frames with the SDN's goal (ring) and mode (frame colour); "
              "`replay_teacher.html`, `replay_closed_loop.html`: Meshcat replays of the teacher's "
              "first tour and of the arm driven by the SDN from the camera, with the active "
              "goal drawn; `report.html`: this report with the figures inline.", "",
              "## Time", "", stage_times(m["timings"]), ""]
    return "\n".join(lines) + footer(m)


SUITCASE_TARGETS = {"restart_spread_deg": 2.0, "sdn_successes": 9}


def _mode_count_lines(m: dict) -> list[str]:
    """The suitcase's K: the curve and the choice (``modes="auto"``), or that it was set."""
    k = m["num_modes"]
    s = m["selection"]
    if s is None:
        return ["## Number of modes", "",
                f"K = {k} was set in the config (`modes: {k}`), not chosen from the data.", ""]
    closed = s["criterion"] == "closed_loop"
    if closed:
        best_error = min(s["curve"], key=lambda c: c["closed_loop_error"])
        single = (" (one held-out episode: no standard error, so the least error)"
                  if best_error["closed_loop_standard_error"] == 0 else "")
        rule = (f"the smallest K whose closed-loop error on the held-out demonstrations is "
                f"within {s['tolerance']:g} standard error(s) of the best K's{single} (the arm "
                "driven from each held-out episode's first posture from the rendered images; an "
                "episode's error is the mean over its frames of the largest joint distance from "
                "the demonstrated arm, rad; a K's error is the mean over the episodes, ± its "
                "standard error)")
    elif s["criterion"] == "bic":
        rule = "the K of least BIC on the training frames"
    else:
        rule = (f"the smallest K whose NLL on held-out demonstrations is within "
                f"{s['tolerance']:g} nats/sample of the best K's")
    best = "least closed-loop error" if closed else "lowest training NLL"
    held = len(s["heldout_episodes"])
    if s["splits"] == 1:
        fitted = (f"Fitted on the training frames less {held} whole held-out episode(s) "
                  f"({s['heldout_samples']} frames held out, {s['train_samples']} fitted); "
                  f"each K scored by its best restart ({best}, no labels).")
    else:
        fitted = (f"Scored on {s['splits']} disjoint held-out sets of {held // s['splits']} "
                  f"whole episode(s) each ({held} episodes and {s['heldout_samples']} frames "
                  f"held out in all; each split fitted on the other training frames, about "
                  f"{s['train_samples']}); each K scored by each split's best restart ({best}, "
                  "no labels), pooled over the splits' held-out episodes.")
    lines = ["## Number of modes (chosen from the data, not set)", "",
             f"K = {s['chosen']}, chosen by the `{s['criterion']}` criterion: {rule}. {fitted} "
             "The SDN restarts and the MDN use this K.", "",
             "| K | closed-loop error ± s.e. (rad) | every fit's closed-loop error"
             + (" (split by split)" if s["splits"] > 1 else "") + " | "
             "held-out NLL | training NLL | modes used | seconds |",
             "|---|---|---|---|---|---|---|"]
    for c in s["curve"]:
        mark = " (chosen)" if c["num_modes"] == s["chosen"] else ""
        errors = c["restart_closed_loop_error"]
        lines.append(f"| {c['num_modes']}{mark} | "
                     + ("–" if c["closed_loop_error"] is None
                        else f"{c['closed_loop_error']:.3f} ± "
                        f"{c['closed_loop_standard_error']:.3f}") + " | "
                     + (", ".join(f"{v:.3f}" for v in errors) if errors else "–")
                     + f" | {c['heldout_nll']:.4f} | {c['train_nll']:.4f} | "
                     f"{c['used_modes']} | {c['seconds']:.0f} |")
    largest = max(c["num_modes"] for c in s["curve"])
    if s["chosen"] == largest == m["config"]["selection"]["max_modes"]:
        lines += ["", f"K = {largest} is the largest K the search tried "
                  "(`selection.max_modes`): the criterion had not levelled off there."]
    if s["chosen"] != 2:
        lines += ["", f"The demonstrator has two phases (two hand-picked goals); the criterion "
                  f"chose K = {s['chosen']}, and every number below is at that K (the goal "
                  "errors are those of the learned modes matched to the hand-picked goals)."]
    return lines + [""]


def _sdn_modes_lines(m: dict) -> list[str]:
    """Every mode of the chosen SDN: share, per-phase share, distance to the hand-picked goals."""
    lines = ["Modes of the chosen SDN (argmax share of the demonstration frames; largest "
              "joint distance of its goal to each hand-picked goal):", "",
              "| mode | share | share of 'under the lip' / 'opening' frames | to the via goal "
              "(deg) | to the goal above the case (deg) | matched to |",
              "|---|---|---|---|---|---|"]
    names = ["via (under the lip)", "above the case"]
    for r in m["sdn_modes"]:
        phase = " / ".join(f"{v:.3f}" for v in r["share_per_phase"])
        dist = r["distance_to_goals_deg"]
        lines.append(f"| {r['mode']} | {r['share']:.3f} | {phase} | {dist[0]:.1f} | "
                     f"{dist[1]:.1f} | "
                     f"{'–' if r['matched_goal'] is None else names[r['matched_goal']]} |")
    return lines + [""]


def _corrections_lines(m: dict, config) -> list[str]:
    """The suitcase's rounds of kinesthetic corrections, if any."""
    if not m["corrections"]:
        return []
    opened = m["opened_angle_deg"]
    lines = ["## Kinesthetic corrections", "",
             f"Up to {config.corrections.rounds} rounds (`corrections`). Each drives the arm with "
             f"the chosen SDN restart from {config.corrections.postures} new start postures; "
             f"where the lid does not open past {opened:.0f}°, the guiding hand takes over from "
             "where the arm came to rest and demonstrates the opening from there. The corrections "
             "that open the lid join the demonstrations, the restarts are retrained and the "
             "restart chosen again; the rounds stop when the SDN opens the lid from every "
             "posture. The tables above are of the restarts after the last round; the CNN and "
             "the MDN are trained on the same final demonstrations.", "",
             "| round | SDN opened the lid | corrections recorded | kept (lid opened) | "
             "demonstrations after | restart chosen |", "|---|---|---|---|---|---|"]
    for r in m["corrections"]:
        chosen = "–" if r["chosen_seed"] is None else str(r["chosen_seed"])
        lines.append(f"| {r['round']} | {r['sdn_successes']}/{r['postures']} | "
                     f"{r['corrections']} | {r['kept']} | {r['episodes']} | {chosen} |")
    return lines + [""]


def suitcase_report(result, config) -> str:
    """report.md of the suitcase pipeline, from its SuitcaseResult and config."""
    m = result.to_dict()
    k = m["num_modes"]
    d = m["data"]
    cl = m["closed_loop"]
    opened = m["opened_angle_deg"]
    lines = ["# Suitcase: PD laws that open a suitcase, identified from images", "",
             f"Made by `sdn-drake suitcase` (seed {config.seed}, {config.num_seeds} SDN restarts "
             f"with K = {k} ("
             + (f"chosen by the `{m['modes_chosen_by']}` criterion" if m['selection'] else 'set')
             + "), "
             f"{d['recorded_episodes']} kinesthetic demonstrations"
             + (f" ({d['under_lip_episodes']} of them from rest under the lip)"
                if d["under_lip_episodes"] else "")
             + f" of which {d['demonstrations_opened']} leave the lid past {opened:.0f}°, "
             f"{d['episodes'] - d['correction_episodes']} learned from "
             f"(`{config.keep_demonstrations}`)"
             + (f" and {d['correction_episodes']} correction(s)" if m["corrections"] else "")
             + ", "
             f"{d['frames']} frames of {d['image_size']}×{d['image_size']} RGB, "
             f"{d['training_frames']} of them used for training: `{config.training_frames}`). "
             f"Demonstration actions: `{d['action_source']}`; the guiding hand starts lifting "
             f"once every joint is within a random {d['switch_distance_rad'][0]:.2f}–"
             f"{d['switch_distance_rad'][1]:.2f} rad of the via point. The law is u = −kp (q − goal) − kd v with the "
             "known gains (desired accelerations through Drake's InverseDynamics); each mode's "
             "goal is learned.", ""] + _mode_count_lines(m) + _sdn_modes_lines(m) + [
             "## Identified goals", "",
             "Largest joint error (deg) of each mode's goal against the hand-picked goal the "
             "demonstrator aims at (evaluation only; the demonstrator adds Gaussian noise of "
             f"{d['via_noise_deg']:.1f}° (under the lip) and {d['goal_noise_deg']:.1f}° (above "
             "the case) per joint and episode), and agreement of the argmax mode with the "
             "demonstrator's phase:", "",
             "| seed | under the lip (deg) | above the case (deg) | phase agreement | "
             "training NLL | closed-loop error on the demonstrations (rad) | lid opened from the "
             "new postures | seconds | chosen |", "|---|---|---|---|---|---|---|---|---|"]
    trials = m["closed_loop"]["sdn"]["trials"]
    for r in m["sdn_seeds"]:
        e = r["goal_error_deg"]
        tracking = "–" if r["tracking_error"] is None else f"{r['tracking_error']:.3f}"
        lines.append(f"| {r['seed']} | {e[0]:.2f} | {e[1]:.2f} | {r['phase_agreement']:.3f} | "
                     f"{r['training_nll']:.4f} | {tracking} | {r['trial_successes']}/{trials} | "
                     f"{r['training_seconds']:.0f} | {'yes' if r['chosen'] else ''} |")
    good = sum(r["trial_successes"] >= SUITCASE_TARGETS["sdn_successes"] * trials / 10
               for r in m["sdn_seeds"])
    lines += ["", "The restart is chosen by "
              + ("its closed-loop error on the demonstrations (the arm driven from each "
                 "demonstration's first posture, from images; no labels)"
                 if config.restart_choice == "closed_loop" else "the lowest training NLL")
              + f" (`restart_choice: {config.restart_choice}`). Every restart is also run from "
              f"the closed loop's new start postures (evaluation only): {good} of the "
              f"{len(m['sdn_seeds'])} restarts open the lid in at least "
              f"{SUITCASE_TARGETS['sdn_successes']} of every 10 trials."]
    spread = m["restart_spread_deg"]
    lines += ["", f"Goals consistent across restarts: largest deviation of a restart's goal "
              f"from the restarts' mean {spread:.2f}° (target ≤ "
              f"{SUITCASE_TARGETS['restart_spread_deg']}°: "
              f"{'met' if spread <= SUITCASE_TARGETS['restart_spread_deg'] else 'missed'}).", ""]
    lines += _corrections_lines(m, config) + [
              "## Closed loop from images", "",
              f"Each model drives the arm from the rendered head-camera image (and the joint "
              f"state the PD law reads) for {config.duration:g} s from {config.trials} start "
              f"postures not in the demonstrations. Success: final lid angle above "
              f"{opened:.0f}°. The CNN and the MDN predict the goal from the image and drive the "
              "same PD law (`LawPolicyController`); the oracle switches the hand-picked goals "
              "on the arm state (a perfect switch, for reference). "
              + ("The SDN applies its most probable mode at every control period "
                 "(`switch: argmax`)"
                 if config.switch == "argmax" else
                 "The SDN draws its mode from the switch's probabilities at every control "
                 "period, here and in every other closed loop of this run (`switch: sample`; "
                 "seeded, each trial on its own stream of draws)")
              + "; the MDN applies its most probable component.",
              "", "| controller | successes | final lid angle per trial (deg) |", "|---|---|---|"]
    names = {"sdn": "SDN (chosen restart)", "cnn": "CNN (goal regressor)",
             "mdn": f"MDN (K = {k})", "oracle": "oracle switch, hand-picked goals"}
    for key, label in names.items():
        t = cl[key]
        lines.append(f"| {label} | {t['successes']}/{t['trials']} | "
                     + ", ".join(f"{a:.1f}" for a in t["final_lid_deg"]) + " |")
    sdn_ok = cl["sdn"]["successes"] >= SUITCASE_TARGETS["sdn_successes"] * \
        cl["sdn"]["trials"] / 10
    probe, cover = m["lid_probe"], m["phase_coverage"]
    lines += ["", f"Target: SDN lid past {opened:.0f}° in ≥ 9 of 10 trials: "
              f"{'met' if sdn_ok else 'missed'}.", "",
              "## What the switch reads", "",
              "The arm at rest at the chosen SDN's learned via goal (where a controller that "
              "keeps the via mode comes to rest), rendered with the lid lifted by "
              + ", ".join(f"{a:g}°" for a in probe["lid_deg"])
              + ": the switch's probability of the via mode "
              + ", ".join(f"{p:.3f}" for p in probe["via_mode_probability"])
              + ". A switch that reads the arm opens there whatever the lid; one that reads the "
              "lid waits under the lip while the lid is shut.", "",
              f"In the demonstrations the lid is shut (below 1°) in "
              f"{cover['under_the_lip_frames_lid_shut']} of the {cover['under_the_lip_frames']} "
              f"under-the-lip frames and in {cover['opening_frames_lid_shut']} of the "
              f"{cover['opening_frames']} opening frames, and "
              f"{cover['frames_within_0.04_rad_of_via']} frames have every joint within 0.04 rad "
              "of the via point (phases and lid angles: evaluation only).", "",
              "## Time", "",
              f"Contact simulation (hydroelastic, SAP, {d['time_step_s'] * 1e3:g} ms steps): "
              f"{d['sim_seconds']:.1f} s wall for the demonstrations, "
              f"{d['sim_seconds_per_simulated_second']:.2f} s per simulated second. Rendering: "
              f"{d['render_fps']:.0f} frames/s while recording. Closed loops (rendering and "
              "image models included): "
              + ", ".join(f"{k} {v['sim_seconds'] + v['render_seconds']:.0f} s "
                          f"(render {v['render_seconds']:.1f} s)" for k, v in cl.items()) + ".",
              "", "Stages: " + stage_times(m["timings"]) + ".", "",
              "## Figures", ""] + (
              ["- `mode_count.png`: held-out and training NLL per K; beside it the closed-loop "
               "error per K (every restart and the best) or BIC / N; the chosen K."]
              if m["selection"] else []) + [
              f"- `goals_in_image.png`: the {k} identified goals (tool point) drawn into a "
              "demonstration frame, with the hand-picked ones (the paper's suitcase figure).",
              "- `lid_and_mode.png`: lid angle and active mode over time, for a demonstration "
              "and for the SDN's closed loop.",
              "- `switching_sequence.png`: SDN switch probabilities and MDN mixture weights "
              "along the first demonstration, with the demonstrator's phase.", ""]
    return "\n".join(lines) + footer(m)


def stability_report(result: dict) -> str:
    """stability.md from the dict of stability.json."""
    lines = ["# Per-mode stability of the learned laws (Drake)", "",
             f"Checkpoint: `{result['checkpoint']}`. Each mode's PD law is held fixed in closed "
             "loop with the pendulum (Drake primitives: AffineSystem, Saturation, PendulumPlant); "
             "equilibria are found by Drake's MathematicalProgram on the AutoDiff diagram and "
             "linearised with `Linearize`.", "",
             "| mode | kp | kd | energy | equilibrium | θ* (rad, 0 = hanging) | eigenvalues | "
             "verdict |", "|---|---|---|---|---|---|---|---|"]
    for m in result["modes"]:
        p = m["parameters"]
        for i, eq in enumerate(m["equilibria"] or [None]):
            head = (f"| {m['mode']} | {p['kp']:.3f} | {p['kd']:.3f} | {m['energy']['effect']} "
                    if i == 0 else "| | | | ")
            if eq is None:
                lines.append(head + "| none found | | | |")
                continue
            eig = ", ".join(f"{re:.3f}{im:+.3f}i" for re, im in eq["eigenvalues"])
            sat = " (torque saturated there)" if eq["saturated"] else ""
            lines.append(head + f"| {eq['name']}{sat} | {eq['state'][0]:.4f} | {eig} | "
                         f"{eq['verdict']} |")
    lines += ["", "## Region-of-attraction certificates", ""]
    for m in result["modes"]:
        c = m["certificate"]
        if c is None:
            lines.append(f"- mode {m['mode']}: no certificate (no stable, unsaturated "
                         "equilibrium).")
            continue
        chk = c["check"]
        lines.append(f"- mode {m['mode']} about {c['equilibrium']}: V(d, w) ≤ {c['level']:.4f}, "
                     f"area {c['area']:.3f} rad²/s (level limited by {c['level_limited_by']}); "
                     f"{c['approximation']}. Boundary check ({chk['boundary_samples']} states, "
                     f"{chk['duration_s']:.0f} s): {chk['converged_continuous']:.0%} converge in "
                     f"the true continuous loop, {chk['converged_sampled_20hz']:.0%} with the "
                     "20 Hz zero-order hold.")
        lines.append(f"  V = `{c['polynomial']}`")
    sc = result["sequential_composition"]
    lines += ["", "## Sequential composition", ""]
    if sc is None:
        lines.append("No mode has a certified upright equilibrium, so there is no balance funnel "
                     "to compose with.")
    else:
        lines += [f"- Balance mode (found without labels: the mode with a certified stable upright "
                  f"equilibrium): {sc['balance_mode']}.",
                  f"- Grid states where the SDN picks balance that lie inside its certificate: "
                  f"{_pct(sc['grid_balance_inside'])}; certified states where the "
                  f"SDN picks balance: {_pct(sc['grid_inside_picked_balance'])}.",
                  f"- Swing-ups ({sc['swing_up_episodes']} SDN closed loops): "
                  f"{sc['switches_into_balance']} switches into balance, "
                  f"{_pct(sc['switches_inside'])} of them inside the certificate, "
                  f"{_pct(sc['switches_reaching'])} reaching it before leaving balance; "
                  f"{_pct(sc['episodes_balanced'])} of episodes end balanced."]
    lines += whole_controller_lines(result.get("whole_controller"))
    lq = result["lqr_comparison"]
    lines += ["", "## Balance gains beside Drake's LQR", "", f"{lq['note']}.", "",
              "| law | gains [kp, kd] | closed-loop eigenvalues at upright |", "|---|---|---|"]
    for name in ("lqr", "teacher", "learned"):
        if name in lq:
            eig = ", ".join(f"{re:.3f}{im:+.3f}i" for re, im in lq[name]["eigenvalues"])
            gains = ", ".join(f"{g:.3f}" for g in lq[name]["gains"])
            lines.append(f"| {name} | [{gains}] | {eig} |")
    return "\n".join(lines) + "\n"


def whole_controller_lines(whole: dict | None) -> list[str]:
    """The 'controller as a whole' section: a verdict per part, with saturation in the proof."""
    lines = ["", "## The controller as a whole (saturation in the proof)", ""]
    if whole is None:
        return lines + ["Not analysed: no mode has a certified upright equilibrium."]
    lines += ["| part | verdict | reason |", "|---|---|---|"]
    for part, row in whole["parts"].items():
        lines.append(f"| {part.replace('_', ' ')} | {row['verdict']} | {row['reason']} |")
    balance, composition = whole["balance"], whole["composition"]
    if "certificate" in balance:
        c = balance["certificate"]
        lines += ["", f"- Saturated balance loop: V (a polynomial in e, w) at level {c['level']:.4g} "
                  f"(limited by {c['limited_by']}), |e| ≤ {c['angle_bound_rad']} rad, area "
                  f"{c['area_rad2_per_s']:.2f} rad²/s; {c['sin_model']}; {c['saturation']}; "
                  f"solver {c['solver']}.",
                  f"- Grid states where the SDN picks balance inside it: "
                  f"{_pct(balance['balance_grid_inside_certificate'])} (inside the true region "
                  f"of attraction, by simulation: "
                  f"{_pct(balance['balance_grid_inside_true_roa_continuous'])})."]
    if composition.get("entries_into_balance") is not None:
        lines.append(f"- Switches into balance over {composition['episodes']} SDN swing-ups that "
                     f"land inside it: {_pct(composition['entries_inside_fraction'])} of "
                     f"{composition['entries_into_balance']}; samples of the switching surface "
                     f"inside it: {_pct(composition['switching_surface_inside_fraction'])}.")
    lines.append(f"- Swing-up (pump and spin): {whole['swing_up']['verdict']}. "
                 f"{whole['swing_up']['reason']}")
    return lines


def _pct(x):
    return "–" if x is None else f"{x:.1%}"


def sweep_report(rows: list[dict], effects: list[dict]) -> str:
    """sweep.md from the sweep's summary rows and its per-axis effects."""
    lines = ["# Ablation: initialisation × batch size × temperature annealing × cross-entropy "
             "regulariser", "",
             "`goals`: the label-free implied-goal start of the pipelines; `random`: goals at "
             "random demonstrated positions. RMSE is over the held-out half of the frames.", "",
             "| setting | runs | median RMSE (deg) | mean RMSE (deg) | runs recovering all goals "
             "| s per run |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['setting']} | {r['runs']} | {r['rmse_deg_median']:.3f} | "
                     f"{r['rmse_deg_mean']:.3f} | {r['all_goals_recovered']} | "
                     f"{r['seconds_mean']:.0f} |")
    if effects:
        lines += ["", "## Do annealing and the regulariser matter?", "",
                  "Per initialisation, runs with and without each, pooled over the other axes; "
                  "p is a two-sided Mann–Whitney U test of the run RMSEs.", "",
                  "| init | axis | median RMSE with / without (deg) | all goals with / without "
                  "| runs with / without | p |", "|---|---|---|---|---|---|"]
        for e in effects:
            p = "–" if e["mann_whitney_p"] is None else f"{e['mann_whitney_p']:.3g}"
            lines.append(f"| {e['init']} | {e['axis']} | {e['median_rmse_deg_with']:.3f} / "
                         f"{e['median_rmse_deg_without']:.3f} | "
                         f"{e['all_goals_share_with']:.0%} / {e['all_goals_share_without']:.0%} | "
                         f"{e['runs_with']} / {e['runs_without']} | {p} |")
    return "\n".join(lines) + "\n"


def plant_stability_table(stability: dict, num_joints: int) -> list[str]:
    """The per-mode analysis on a plant (``analyse_plant_modes``, ``stability.json``) as
    Markdown table lines: equilibrium, offset from the law's reference, eigenvalues, verdict,
    whether the switch keeps the mode there, and the certified region of attraction."""
    def numbers(values, digits=4):
        return ", ".join(f"{v:.{digits}g}" for v in values)
    lines = ["| mode | equilibrium q | offset from reference | max Re(eig) (1/s) | verdict "
             "| mode active there | region of attraction |", "|---|---|---|---|---|---|---|"]
    for m in stability["modes"]:
        eq = m["equilibrium"]
        offset = m.get("offset_from_reference")
        roa = m.get("region_of_attraction")
        if not roa:
            region = "–"
        elif not roa["certified"]:
            region = f"not certified: {roa['reason']}"
        else:
            region = (f"(x − x*)ᵀP(x − x*) ≤ {roa['level']:.3g} (limited by {roa['limited_by']});"
                      f" half-widths {numbers(roa['half_widths'], 3)}; "
                      f"{roa['boundary_converged']}/{roa['boundary_checks']} boundary states "
                      f"converge")
        lines.append(
            f"| {m['mode']} | {'–' if eq is None else numbers(eq[:num_joints])} | "
            f"{'–' if offset is None else numbers(offset, 3)} | "
            f"{'–' if eq is None else format(m['max_real_eigenvalue'], '.3g')} | "
            f"{m['verdict']} | {m.get('mode_active_at_equilibrium', '–')} | {region} |")
    return lines


def plant_stability_report(stability: dict, num_joints: int) -> str:
    """``stability.md`` of ``sdn-drake analyse --plant``: every mode on the plant."""
    lines = [f"# Modes of {stability.get('checkpoint', 'the SDN')} on {stability['plant']}", "",
             f"{stability['joints']} joints, {stability['actuators']} actuators "
             f"({stability['actuation']}).", "", *plant_stability_table(stability, num_joints),
             "", stability["notes"], ""]
    return "\n".join(lines)
