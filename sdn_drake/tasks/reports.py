"""Every markdown report, rendered in one place from the pipelines' typed results.

Physical numbers come from the specs (``GYM_PENDULUM``), never retyped here.
"""

from dataclasses import asdict
from importlib import resources
from string import Template

import numpy as np

from sdn_drake.laws import PARAMETER_NAMES
from sdn_drake.linear_laws import LinearLawFamily
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.viz.figures import FIXED_NAMES, ROLE_NAMES, option_names

PAPER_TABLE_1 = {"teacher": (-0.812, 0.514), "sdn": (-0.857, 0.621), "fc": (-0.850, 0.538)}
PAPER_TABLE_2 = {"sdn": 0.8, "cnn": 1.47, "mdn": 3.95}
GOAL_RECOVERED_DEG = 2.0


def stage_times(timings: dict) -> str:
    """"recording 10 s, training 145 s, ..." from a pipeline's ``{stage}_s`` wall times (s)."""
    return ", ".join(f"{name.removesuffix('_s').replace('_', ' ')} {seconds:.0f} s"
                     for name, seconds in timings.items())


BLANK = type("Blank", (), {"__repr__": lambda self: "BLANK"})()
"""A :func:`markdown_table` cell left blank (``| |``): a row that continues the one above, a
corner header."""


def markdown_table(header: list, rows: list[list]) -> str:
    """A Markdown table: one header row, then ``rows`` (cells as text, ``str`` of any other
    value; ``|`` in a cell is escaped; :data:`BLANK` cells are left blank)."""
    def cell(value):
        return " " if value is BLANK else " " + str(value).replace("|", "\\|") + " "

    def line(cells):
        return "|" + "|".join(cell(c) for c in cells) + "|"
    return "\n".join([line(header), "|" + "---|" * len(header)] + [line(r) for r in rows])


def footer(m: dict) -> str:
    """The provenance line that ends every report (``m["provenance"]``)."""
    p = m["provenance"]
    return ("\n---\n\nMade by sdn-drake " + f"{p['sdn_drake']} (commit {p['commit'] or 'unknown'}) "
            f"with drake {p['drake']}, torch {p['torch']}, numpy {p['numpy']}, Python "
            f"{p['python']} on {p['processor']}; the full config is in `metrics.json`.\n")


def template(name: str) -> Template:
    """The report template ``templates/<name>`` of this package (``$field`` placeholders)."""
    return Template(resources.files("sdn_drake.tasks").joinpath(f"templates/{name}")
                    .read_text(encoding="utf-8"))


def _yes(flag: bool) -> str:
    return "yes" if flag else ""


QUICK_SETTINGS = ("**Quick settings**: a smoke test of every stage. These settings are too small "
                  "to identify the laws; read the numbers below as such.\n\n")
PENDULUM_NAMES = {"teacher": "hybrid controller (teacher)",
                  "sdn": "SDN PID (chosen by likelihood)", "fc": "fully connected",
                  "mdn": "mixture density network",
                  "moe": "mixture of linear experts, EM (chosen by likelihood)"}


def pendulum_report(result, config) -> str:
    """report.md of the pendulum pipeline, from its PendulumResult and config."""
    m = asdict(result)
    c, t, v, teacher = m["controllers"], m["targets"], m["sdn_vs_moe"], config.teacher
    table_1 = [[label, f"{c[key]['mean_reward']:.3f} ± {c[key]['std_reward']:.3f}",
                "–" if key not in PAPER_TABLE_1 else
                f"{PAPER_TABLE_1[key][0]:.3f} ± {PAPER_TABLE_1[key][1]:.3f}"]
               for key, label in PENDULUM_NAMES.items()]
    laws = [[r["mode"], r["teacher_mode"], f"{r['kp']:.3f}", f"{r['kd']:.3f}",
             f"{r['noise']:.3f}", r["teacher_kp"], r["teacher_kd"], f"{r['teacher_noise']:.3f}"]
            for r in m["learned_modes"]]
    restarts = [[r["seed"], f"{r['mean_reward']:.3f}", f"{r['mode_agreement']:.3f}",
                 f"{r['gain_rel_error']:.3f}", f"{r['training_nll']:.4f}",
                 f"{r['training_seconds']:.1f}", _yes(r["chosen"])] for r in m["sdn_seeds"]]
    gap = (c["sdn"]["mean_reward"] - c["teacher"]["mean_reward"]) / abs(
        c["teacher"]["mean_reward"]) * 100
    demonstrations = m["demonstrations"]
    return template("pendulum.md").substitute(
        quick=QUICK_SETTINGS if config.is_smoke_test() else "", seed=config.seed,
        num_seeds=config.num_seeds, samples=demonstrations["samples"],
        eval_episodes=config.eval_episodes, episode_steps=GYM_PENDULUM.episode_steps,
        table_1=markdown_table(["controller", "this run", "paper"], table_1),
        gap=f"{abs(gap):.1f}", direction="worse" if gap < 0 else "better",
        limit=f"{GYM_PENDULUM.torque_limit:g}",
        laws_table=markdown_table(["learned mode", "matched teacher mode", "kp", "kd", "noise",
                                   "teacher kp", "teacher kd", "teacher noise"], laws),
        restart_episodes=min(config.restart_eval_episodes, config.eval_episodes),
        teacher_restart_reward=f"{t['teacher_restart_reward']:.3f}",
        restarts_table=markdown_table(["seed", "mean reward", "mode agreement", "gain error",
                                       "training NLL", "seconds", "chosen"], restarts),
        **_mixture_of_experts_fields(m, config),
        teacher_target="met" if t["teacher_at_least_paper"] else "NOT met",
        teacher_reward=f"{c['teacher']['mean_reward']:.3f}",
        seeds_meeting_all=t["seeds_meeting_all"], seeds_total=t["seeds_total"],
        seeds_within=t["seeds_within_3pct_reward"], beats_fc="yes" if t["chosen_sdn_beats_fc"]
        else "no", faster="yes" if v["sdn_fits_at_least_as_fast"] else "no",
        agrees="yes" if v["sdn_agrees_at_least_as_well"] else "no",
        sdn_agreement=f"{v['sdn']['mode_agreement']:.2%}",
        moe_agreement=f"{v['moe']['mode_agreement']:.2%}",
        pump_kd=f"{teacher.pump_kd:g}", spin_kd=f"{teacher.spin_kd:g}",
        balance_kp=f"{teacher.balance_kp:g}", balance_kd=f"{teacher.balance_kd:+g}",
        balance_angle=f"{teacher.balance_angle:g}",
        saturated=_percentages(demonstrations["saturated_fraction"]),
        episodes=demonstrations["episodes"], demo_episode_steps=config.demo_episode_steps,
        demo_start_speed=config.demo_start_speed, action_noise=config.action_noise,
        mode_fractions=_percentages(demonstrations["mode_fractions"]),
        temperature_start=config.sdn.temperature.start,
        temperature_end=config.sdn.temperature.end, epochs=config.sdn.epochs,
        relaxation=config.sdn.relaxation, regulariser_weight=config.sdn.regulariser_weight,
        **_pendulum_stability_fields(m), times=stage_times(m["timings"])) + footer(m)


def _percentages(fractions: dict) -> str:
    return ", ".join(f"{k} {v:.0%}" for k, v in fractions.items())


def _mixture_of_experts_fields(m: dict, config) -> dict:
    """The pendulum report's fields on the SDN beside the mixture of experts fitted by EM."""
    moe, v = config.moe, m["sdn_vs_moe"]
    rows = [[r["seed"], f"{r['mode_agreement']:.3f}", f"{r['gain_rel_error']:.4f}",
             f"{r['training_nll']:.4f}", r["iterations"], "yes" if r["converged"] else "no",
             f"{r['training_seconds']:.1f}", _yes(r["chosen"])] for r in m["moe_seeds"]]
    versus = [["fit seconds per restart (mean)", *(f"{v[k]['seconds_per_restart']:.1f}"
                                                   for k in ("sdn", "moe"))],
              ["mode agreement (chosen restart)", *(f"{v[k]['mode_agreement']:.4f}"
                                                    for k in ("sdn", "moe"))],
              ["largest gain error (chosen restart)", *(f"{v[k]['gain_rel_error']:.4f}"
                                                        for k in ("sdn", "moe"))],
              ["closed-loop mean reward (chosen restart)", *(f"{v[k]['mean_reward']:.3f}"
                                                             for k in ("sdn", "moe"))]]
    return {"censored": "censored" if moe.censored else "uncensored (saturation ignored)",
            "gate": "the standardised features and their pairwise products (a quadratic "
            "log-linear gate)" if moe.quadratic_gate else
            "the standardised features (a linear log-linear gate)",
            "gate_l2": f"{moe.gate_l2:g}", "moe_restarts": len(m["moe_seeds"]),
            "versus_table": markdown_table([BLANK, "SDN", "mixture of experts (EM)"], versus),
            "moe_table": markdown_table(["seed", "mode agreement", "gain error", "training NLL",
                                         "EM iterations", "converged", "seconds", "chosen"],
                                        rows),
            "sdn_seconds": f"{v['sdn']['seconds_per_restart']:.1f}",
            "moe_seconds": f"{v['moe']['seconds_per_restart']:.1f}"}


def _pendulum_stability_fields(m: dict) -> dict:
    """The pendulum report's per-mode stability table, sequential composition and the
    controller as a whole."""
    rows = []
    for s_mode, row in zip(m["stability"]["modes"], m["learned_modes"]):
        c = s_mode["certified"]
        rows.append([s_mode["mode"], row["teacher_mode"], s_mode["energy"],
                     ", ".join(f"{k}: {v}" for k, v in s_mode["equilibria"].items()) or "none",
                     "–" if c is None else
                     f"{c['equilibrium']}, {c['area']:.2f}, "
                     f"{c['boundary_converged']['converged_continuous']:.0%} / "
                     f"{c['boundary_converged']['converged_sampled_20hz']:.0%}"])
    sc = m["stability"]["sequential_composition"]

    def pct(x):
        return "–" if x is None else f"{x:.0%}"
    composition = (
        "No mode has a certified upright equilibrium: no balance funnel." if sc is None else
        f"Sequential composition: {pct(sc['grid_balance_inside'])} of the grid states where "
        "the SDN picks balance lie inside the balance certificate; over "
        f"{sc['swing_up_episodes']} SDN swing-ups, {pct(sc['switches_inside'])} of the "
        f"{sc['switches_into_balance']} switches into balance land inside it, "
        f"{pct(sc['switches_reaching'])} reach it before leaving balance, and "
        f"{pct(sc['episodes_balanced'])} of episodes end balanced.")
    header = ["mode", "matched teacher mode", "energy", "equilibria", "certificate (area "
              "rad²/s, boundary states converging: continuous / 20 Hz)"]
    return {"stability_table": markdown_table(header, rows), "composition": composition,
            "whole_controller": "\n" + "\n".join(
                whole_controller_lines(m["stability"].get("whole_controller")))}


def inspection_report(result, config) -> str:
    """report.md of the inspection pipeline, from its InspectionResult and config."""
    m = asdict(result)
    r, d, cl = m["rmse_deg"], m["data"], m["closed_loop"]
    restarts = [[s["seed"], f"{s['rmse_deg']:.3f}", s["goals_recovered"],
                 f"{s['training_nll']:.4f}", f"{s['training_seconds']:.0f}", _yes(s["chosen"])]
                for s in m["sdn_seeds"]]
    certificates = "; ".join(f"mode {c['mode']}: {c['verdict']}" for c in m["goal_certificates"])
    if m["goal_certificates"]:
        certificates += f". {m['goal_certificates'][0]['statement']}."
    return template("inspection.md").substitute(
        seed=config.seed, num_seeds=config.num_seeds, frames=d["frames"],
        image_size=d["image_size"], render_fps=f"{d['render_fps']:.0f}",
        table_2=markdown_table(["model", "this run", "paper"],
                               [[key.upper(), f"{r[key]:.3f}", PAPER_TABLE_2[key]]
                                for key in ("sdn", "cnn", "mdn")]),
        tolerance=GOAL_RECOVERED_DEG, goals_recovered=m["goals_recovered"],
        num_goals=m["num_goals"], seeds_recovering_all=m["seeds_recovering_all_goals"],
        num_restarts=len(m["sdn_seeds"]),
        restarts_table=markdown_table(["seed", "RMSE (deg)", "goals recovered", "training NLL",
                                       "seconds", "chosen"], restarts),
        closed_frames=cl["frames"], tours=cl["tours_simulated"],
        reached=cl["goals_reached_in_order"], reached_tolerance=cl["tolerance"],
        sequence=cl["reached_sequence"],
        goal_stability="; ".join(f"mode {g['mode']}: {g['verdict']} (largest real part "
                                 f"{g['max_real_eigenvalue']:.3f} 1/s)"
                                 for g in m["goal_stability"]),
        certificates=certificates, times=stage_times(m["timings"])) + footer(m)


SUITCASE_TARGETS = {"restart_spread_deg": 2.0, "sdn_successes": 9}


def _selection_rule(s: dict) -> str:
    """How the suitcase's K search chose, in words (``s``: metrics.json's ``selection``)."""
    if s["criterion"] == "closed_loop":
        best_error = min(s["curve"], key=lambda c: c["closed_loop_error"])
        single = (" (one held-out episode: no standard error, so the least error)"
                  if best_error["closed_loop_standard_error"] == 0 else "")
        return (f"the smallest K whose closed-loop error on the held-out demonstrations is "
                f"within {s['tolerance']:g} standard error(s) of the best K's{single} (the arm "
                "driven from each held-out episode's first posture from the rendered images; "
                "an episode's error is the mean over its frames of the largest joint distance "
                "from the demonstrated arm, rad; a K's error is the mean over the episodes, ± "
                "its standard error)")
    if s["criterion"] == "bic":
        return "the K of least BIC on the training frames"
    return (f"the smallest K whose NLL on held-out demonstrations is within "
            f"{s['tolerance']:g} nats/sample of the best K's")


def _mode_count_lines(m: dict) -> list[str]:
    """The suitcase's K: the curve and the choice (``modes="auto"``), or that it was set."""
    k = m["num_modes"]
    s = m["selection"]
    if s is None:
        return ["## Number of modes", "",
                f"K = {k} was set in the config (`modes: {k}`), not chosen from the data.", ""]
    closed = s["criterion"] == "closed_loop"
    rule = _selection_rule(s)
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


def _suitcase_made_by(m: dict, config) -> str:
    """The suitcase report's opening paragraph: what was recorded, learned from and trained."""
    d = m["data"]
    return (f"Made by `sdn-drake suitcase` (seed {config.seed}, {config.num_seeds} SDN restarts "
            f"with K = {m['num_modes']} ("
            + (f"chosen by the `{m['modes_chosen_by']}` criterion" if m["selection"] else "set")
            + f"), {d['recorded_episodes']} kinesthetic demonstrations"
            + (f" ({d['under_lip_episodes']} of them from rest under the lip)"
               if d["under_lip_episodes"] else "")
            + f" of which {d['demonstrations_opened']} leave the lid past "
            f"{m['opened_angle_deg']:.0f}°, {d['episodes'] - d['correction_episodes']} learned "
            f"from (`{config.keep_demonstrations}`)"
            + (f" and {d['correction_episodes']} correction(s)" if m["corrections"] else "")
            + f", {d['frames']} frames of {d['image_size']}×{d['image_size']} RGB, "
            f"{d['training_frames']} of them used for training: `{config.training_frames}`). "
            f"Demonstration actions: `{d['action_source']}`; the guiding hand starts lifting "
            f"once every joint is within a random {d['switch_distance_rad'][0]:.2f}–"
            f"{d['switch_distance_rad'][1]:.2f} rad of the via point. The law is u = −kp (q − "
            "goal) − kd v with the known gains (desired accelerations through Drake's "
            "InverseDynamics); each mode's goal is learned.")


def _section(lines: list[str]) -> str:
    """A report section's lines (ending with an empty one) as text, or "" for none."""
    return "\n".join(lines) + "\n" if lines else ""


def suitcase_report(result, config) -> str:
    """report.md of the suitcase pipeline, from its SuitcaseResult and config."""
    m = asdict(result)
    k, d, cl, opened = m["num_modes"], m["data"], m["closed_loop"], m["opened_angle_deg"]
    trials = cl["sdn"]["trials"]
    goals = [[r["seed"], f"{r['goal_error_deg'][0]:.2f}", f"{r['goal_error_deg'][1]:.2f}",
              f"{r['phase_agreement']:.3f}", f"{r['training_nll']:.4f}",
              "–" if r["tracking_error"] is None else f"{r['tracking_error']:.3f}",
              f"{r['trial_successes']}/{trials}", f"{r['training_seconds']:.0f}",
              _yes(r["chosen"])] for r in m["sdn_seeds"]]
    target = SUITCASE_TARGETS["sdn_successes"]
    spread, spread_target = m["restart_spread_deg"], SUITCASE_TARGETS["restart_spread_deg"]
    names = {"sdn": "SDN (chosen restart)", "cnn": "CNN (goal regressor)",
             "mdn": f"MDN (K = {k})", "oracle": "oracle switch, hand-picked goals"}
    closed = [[label, f"{cl[key]['successes']}/{cl[key]['trials']}",
               ", ".join(f"{a:.1f}" for a in cl[key]["final_lid_deg"])]
              for key, label in names.items()]
    probe, cover = m["lid_probe"], m["phase_coverage"]
    return template("suitcase.md").substitute(
        made_by=_suitcase_made_by(m, config), mode_count=_section(_mode_count_lines(m)),
        sdn_modes=_section(_sdn_modes_lines(m)), via_noise=f"{d['via_noise_deg']:.1f}",
        goal_noise=f"{d['goal_noise_deg']:.1f}",
        goals_table=markdown_table(
            ["seed", "under the lip (deg)", "above the case (deg)", "phase agreement",
             "training NLL", "closed-loop error on the demonstrations (rad)",
             "lid opened from the new postures", "seconds", "chosen"], goals),
        restart_rule="its closed-loop error on the demonstrations (the arm driven from each "
        "demonstration's first posture, from images; no labels)"
        if config.restart_choice == "closed_loop" else "the lowest training NLL",
        restart_choice=config.restart_choice,
        good=sum(r["trial_successes"] >= target * trials / 10 for r in m["sdn_seeds"]),
        num_restarts=len(m["sdn_seeds"]), sdn_successes=target, spread=f"{spread:.2f}",
        spread_target=spread_target,
        spread_verdict="met" if spread <= spread_target else "missed",
        corrections=_section(_corrections_lines(m, config)), duration=f"{config.duration:g}",
        trials=config.trials, opened=f"{opened:.0f}",
        switch_text="The SDN applies its most probable mode at every control period "
        "(`switch: argmax`)" if config.switch == "argmax" else
        "The SDN draws its mode from the switch's probabilities at every control period, here "
        "and in every other closed loop of this run (`switch: sample`; seeded, each trial on "
        "its own stream of draws)",
        closed_table=markdown_table(["controller", "successes",
                                     "final lid angle per trial (deg)"], closed),
        sdn_verdict="met" if cl["sdn"]["successes"] >= target * cl["sdn"]["trials"] / 10
        else "missed",
        probe_angles=", ".join(f"{a:g}°" for a in probe["lid_deg"]),
        probe_probabilities=", ".join(f"{p:.3f}" for p in probe["via_mode_probability"]),
        lip_shut=cover["under_the_lip_frames_lid_shut"], lip_frames=cover["under_the_lip_frames"],
        opening_shut=cover["opening_frames_lid_shut"], opening_frames=cover["opening_frames"],
        near_via=cover["frames_within_0.04_rad_of_via"], time_step=f"{d['time_step_s'] * 1e3:g}",
        sim_seconds=f"{d['sim_seconds']:.1f}",
        sim_per_second=f"{d['sim_seconds_per_simulated_second']:.2f}",
        render_fps=f"{d['render_fps']:.0f}",
        closed_times=", ".join(f"{name} {v['sim_seconds'] + v['render_seconds']:.0f} s "
                               f"(render {v['render_seconds']:.1f} s)" for name, v in cl.items()),
        times=stage_times(m["timings"]), k=k,
        mode_count_figure="- `mode_count.png`: held-out and training NLL per K; beside it the "
        "closed-loop error per K (every restart and the best) or BIC / N; the chosen K.\n"
        if m["selection"] else "") + footer(m)


def stability_report(result: dict) -> str:
    """stability.md from the dict of stability.json."""
    rows = []
    for m in result["modes"]:
        p = m["parameters"]
        for i, eq in enumerate(m["equilibria"] or [None]):
            head = ([m["mode"], f"{p['kp']:.3f}", f"{p['kd']:.3f}", m["energy"]["effect"]]
                    if i == 0 else [BLANK] * 4)
            if eq is None:
                rows.append(head + ["none found", BLANK, BLANK, BLANK])
                continue
            sat = " (torque saturated there)" if eq["saturated"] else ""
            rows.append(head + [eq["name"] + sat, f"{eq['state'][0]:.4f}",
                                _eigenvalues(eq["eigenvalues"]), eq["verdict"]])
    lq = result["lqr_comparison"]
    lqr = [[name, "[" + ", ".join(f"{g:.3f}" for g in lq[name]["gains"]) + "]",
            _eigenvalues(lq[name]["eigenvalues"])]
           for name in ("lqr", "teacher", "learned") if name in lq]
    return template("stability.md").substitute(
        checkpoint=result["checkpoint"],
        modes_table=markdown_table(["mode", "kp", "kd", "energy", "equilibrium",
                                    "θ* (rad, 0 = hanging)", "eigenvalues", "verdict"], rows),
        certificates="\n".join(_certificate_lines(result)),
        composition=_composition_text(result["sequential_composition"]),
        whole_controller="\n".join(whole_controller_lines(result.get("whole_controller"))),
        lqr_note=lq["note"],
        lqr_table=markdown_table(["law", "gains [kp, kd]",
                                  "closed-loop eigenvalues at upright"], lqr))


def _eigenvalues(pairs) -> str:
    """Eigenvalues given as (real, imaginary) pairs, as "-1.000+2.000i, ..."."""
    return ", ".join(f"{re:.3f}{im:+.3f}i" for re, im in pairs)


def _composition_text(sc: dict | None) -> str:
    """stability.md's sequential composition of the swing-up with the balance funnel."""
    if sc is None:
        return ("No mode has a certified upright equilibrium, so there is no balance funnel "
                "to compose with.")
    return "\n".join([
        f"- Balance mode (found without labels: the mode with a certified stable upright "
        f"equilibrium): {sc['balance_mode']}.",
        f"- Grid states where the SDN picks balance that lie inside its certificate: "
        f"{_pct(sc['grid_balance_inside'])}; certified states where the "
        f"SDN picks balance: {_pct(sc['grid_inside_picked_balance'])}.",
        f"- Swing-ups ({sc['swing_up_episodes']} SDN closed loops): "
        f"{sc['switches_into_balance']} switches into balance, "
        f"{_pct(sc['switches_inside'])} of them inside the certificate, "
        f"{_pct(sc['switches_reaching'])} reaching it before leaving balance; "
        f"{_pct(sc['episodes_balanced'])} of episodes end balanced."])


def _certificate_lines(result: dict) -> list[str]:
    """stability.md's region-of-attraction certificate of every mode (or why it has none)."""
    lines = []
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
    return lines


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
    settings = [[r["setting"], r["runs"], f"{r['rmse_deg_median']:.3f}",
                 f"{r['rmse_deg_mean']:.3f}", r["all_goals_recovered"],
                 f"{r['seconds_mean']:.0f}"] for r in rows]
    effects_text = ""
    if effects:
        table = [[e["init"], e["axis"], f"{e['median_rmse_deg_with']:.3f} / "
                  f"{e['median_rmse_deg_without']:.3f}",
                  f"{e['all_goals_share_with']:.0%} / {e['all_goals_share_without']:.0%}",
                  f"{e['runs_with']} / {e['runs_without']}",
                  "–" if e["mann_whitney_p"] is None else f"{e['mann_whitney_p']:.3g}"]
                 for e in effects]
        effects_text = (
            "\n\n## Do annealing and the regulariser matter?\n\nPer initialisation, runs with "
            "and without each, pooled over the other axes; p is a two-sided Mann–Whitney U test "
            "of the run RMSEs.\n\n" + markdown_table(
                ["init", "axis", "median RMSE with / without (deg)", "all goals with / without",
                 "runs with / without", "p"], table))
    return template("sweep.md").substitute(
        settings_table=markdown_table(["setting", "runs", "median RMSE (deg)", "mean RMSE (deg)",
                                       "runs recovering all goals", "s per run"], settings),
        effects=effects_text)


def plant_stability_table(stability: dict, num_joints: int) -> str:
    """The per-mode analysis on a plant (``analyse_plant_modes``, ``stability.json``) as a
    Markdown table: equilibrium, offset from the law's reference, eigenvalues, verdict,
    whether the switch keeps the mode there, and the certified region of attraction."""
    rows = []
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
        rows.append([m["mode"], "–" if eq is None else numbers(eq[:num_joints]),
                     "–" if offset is None else numbers(offset, 3),
                     "–" if eq is None else format(m["max_real_eigenvalue"], ".3g"),
                     m["verdict"], m.get("mode_active_at_equilibrium", "–"), region])
    return markdown_table(["mode", "equilibrium q", "offset from reference",
                           "max Re(eig) (1/s)", "verdict", "mode active there",
                           "region of attraction"], rows)


def plant_stability_report(stability: dict, num_joints: int) -> str:
    """``stability.md`` of ``sdn-drake analyse --plant``: every mode on the plant."""
    return template("plant_stability.md").substitute(
        checkpoint=stability.get("checkpoint", "the SDN"), plant=stability["plant"],
        joints=stability["joints"], actuators=stability["actuators"],
        actuation=stability["actuation"], table=plant_stability_table(stability, num_joints),
        notes=stability["notes"])


def numbers(values, digits: int = 4) -> str:
    """Values as "1.234, 5.678" (``digits`` significant digits)."""
    return ", ".join(f"{v:.{digits}g}" for v in np.ravel(values))


def _identify_law_table(result, family) -> str:
    """identify's law table: one row per mode, the columns in the family's units, after a
    line that says what the law is."""
    u = result.units
    if isinstance(family, LinearLawFamily):
        terms = family.terms[:-1]
        law = (f"u = sum of weight x feature over the terms (PFL terms through the plant's "
               f"collocated partial feedback linearisation), clipped; u in {u['u']}, one "
               f"weight per actuator (joints {list(family.actuated_joints)}). Fixed: "
               f"{', '.join(family.fixed) or 'none'}.")
        header = ["mode", "share", *(f"{t} ({u['terms'][t]})" for t in terms),
                  f"noise ({u['noise']})"]
        rows = [[r.mode, f"{r.share:.3f}", *(numbers(r.weights[t]) for t in terms),
                 numbers(r.noise)] for r in result.laws]
    else:
        law = f"Per joint; u = kp (q - reference) + kd v (+ ki integral), u in {u['u']}."
        header = ["mode", "share", f"kp ({u['kp']})", f"kd ({u['kd']})",
                  f"reference ({u['reference']})", f"noise ({u['noise']})"]
        rows = [[r.mode, f"{r.share:.3f}", numbers(r.kp), numbers(r.kd), numbers(r.reference),
                 numbers(r.noise)] for r in result.laws]
    return law + "\n\n" + markdown_table(header, rows)


def _identify_selection_text(result) -> str:
    """identify's K search section (``--modes auto``), or "" when K was given."""
    s = result.selection
    if s is None:
        return ""
    dropped = (f"The final fits at K = {s['chosen']} left {s['chosen'] - result.num_modes} "
               f"mode(s) unused (under min_usage of the samples); the laws above are the "
               f"{result.num_modes} used.\n\n" if result.num_modes != s["chosen"] else "")
    curve = [[c["num_modes"], f"{c['heldout_nll']:.4f}", f"{c['train_nll']:.4f}",
              f"{c['bic_per_sample']:.4f}", c["used_modes"]] for c in s["curve"]]
    return (f"\n\n## Choosing K: K = {s['chosen']} (criterion: {s['criterion']}, tolerance "
            f"{s['tolerance']} nats/sample)\n\n{dropped}{s['heldout_samples']} samples "
            f"({len(s['heldout_episodes'])} whole episodes, or pieces of one, in {s['splits']} "
            "disjoint held-out set(s)) held out; each K scored by the best restart of each set "
            "by training NLL, pooled over the sets.\n\n"
            + markdown_table(["K", "held-out NLL", "training NLL", "BIC / N", "modes used"],
                             curve))


def identify_report(result, family, figure_names) -> str:
    """report.md: the law table (units), the start, doubts, mode usage, the K curve, restarts,
    stability."""
    linear = isinstance(family, LinearLawFamily)
    restarts = [[r.seed, f"{r.nll:.4f}", r.modes_kept, r.start,
                 "–" if r.mode_agreement is None else f"{r.mode_agreement:.4f}",
                 _yes(r.chosen)] for r in result.restarts]
    p = result.provenance
    return template("identify.md").substitute(
        kind="linear-in-parameters" if linear else "PID",
        samples=result.demonstrations["samples"], episodes=result.demonstrations["episodes"],
        num_joints=family.num_joints, actuation=family.actuation, dt=family.dt,
        actuators=(f"{family.num_actions} actuator(s) on joints "
                   f"{list(family.actuated_joints)}, " if linear else ""),
        learned=", ".join(family.learned),
        fixed=(", ".join(family.fixed) or "none") if linear else
        ", ".join(n for n in PARAMETER_NAMES if n not in family.learned),
        strategy=result.start["strategy"], description=result.start["description"],
        notes="".join(f"Note: {note}.\n" for note in result.notes) + ("\n" if result.notes
                                                                     else ""),
        doubts="\n".join(f"- **{d.kind}**: {d.message}" for d in result.doubts) if
        result.doubts else "None found (noise of each mode against the others', parameters "
        "the data cannot determine, restarts that disagree, K at the search's cap, modes on "
        "few samples).",
        num_modes=result.num_modes, law_table=_identify_law_table(result, family),
        selection=_identify_selection_text(result),
        restarts_table=markdown_table(["seed", "NLL (nats/sample)", "modes kept", "start",
                                       "agreement with demonstrator", "chosen"], restarts),
        stability="" if result.stability is None else
        "\n\n## Each mode held fixed on the plant (`stability.json`)\n\n"
        + plant_stability_table(result.stability, family.num_joints),
        figures="".join(f"\n![{n}]({n})" for n in figure_names), version=p["sdn_drake"],
        commit=p["commit"], drake=p["drake"], torch=p["torch"])


def _options_reach_text(reach: dict) -> str:
    if reach["steps"] is None:
        return "never, within its budget"
    return f"after {reach['steps']} environment steps ({reach['periods']} control periods)"


def _options_task_text(metrics: dict) -> str:
    task = metrics["config"]["task"]
    if metrics["task"] == "pendulum":
        return (f"swing up and hold upright with a {task['torque_limit']} N·m motor (the "
                f"demonstrations had 2 N·m); reward (1 + cos θ_up) / 2 per 0.05 s control "
                f"period, {task['episode_steps']} periods per episode (return at most "
                f"{task['episode_steps']}).")
    return (f"visit the components in the order {task['order']} (the demonstrations toured "
            f"0, 1, 2, 3, 4); reward +1 per component reached in that order (tool within "
            f"{task['reach_tolerance']} m of its hover point), episodes of "
            f"{task['episode_seconds']} s (return at most {len(task['order'])}).")


def options_report(metrics: dict, policy) -> str:
    """report.md of an options run (``sdn-drake options``), from its metrics and checkpoint."""
    from sdn_drake.gym.learners import TARGET_FRACTION   # the rl extra's
    comparison, config = metrics["comparison"], metrics["config"]
    rows = []
    for role, results in metrics["learners"].items():
        finals = [r["curve"][-1]["return"] for r in results]
        learner = config[role]
        rows.append([f"{ROLE_NAMES[role]}, {results[0]['algorithm'].upper()}",
                     f"{np.mean(finals):.2f} ± {np.std(finals):.2f} (seeds)",
                     f"{max(p['return'] for p in comparison['mean_curves'][role]):.2f}",
                     f"{learner['steps']} steps"
                     + (f", hold {learner['hold']}" if role == "scheduler" else "")])
    for name, scores in metrics["fixed"].items():
        rows.append([FIXED_NAMES[name], f"{scores['mean']:.2f} ± {scores['std']:.2f}",
                     "–", "none"])
    methods = markdown_table(["method", "return after training", "best seed-mean curve point",
                              "budget"], rows)
    verdicts = markdown_table(["counted in", "verdict"],
                              [[unit, text] for unit, text in comparison["verdict"].items()])
    names = option_names(policy)
    options_text = "; ".join(names) + "."
    if "planner" in metrics["fixed"]:
        options_text += (" Component → mode (nearest learned goal): "
                         + ", ".join(f"{c} → {m}" for c, m in
                                     enumerate(metrics["fixed"]["planner"]["goal_modes"])) + ".")
    return template("options.md").substitute(
        task=metrics["task"], checkpoint=metrics["checkpoint"], num_modes=policy.num_modes,
        task_text=_options_task_text(metrics), episodes=config["evaluation_episodes"],
        check_env=", ".join(metrics["check_env"]), methods_table=methods,
        options_text=options_text, best=f"{comparison['best_return']:.2f}",
        level=f"{comparison['level']:.2f}", fraction=f"{TARGET_FRACTION:.0%}",
        scheduler_reach=_options_reach_text(comparison["reach"]["scheduler"]),
        raw_reach=_options_reach_text(comparison["reach"]["raw"]),
        raw_best=f"{comparison['raw_best']:.2f}", verdict_table=verdicts,
        first_seed=config["seed"], replay_episode=metrics["replay"]["episode"],
        replay_return=f"{metrics['replay']['return']:.2f}",
        footer=footer(metrics))
