"""The reading RESULTS.md generates from its numbers: per scenario, who leads in success, energy,
speed and clearance, how the success order compares with the paper's, and shared against per-drone
pools. bench/compare_report.py writes it under the tables."""

from __future__ import annotations

import numpy as np

from paper_table5 import PAPER, PAPER_STEPS

# The scripted controllers a comparison flies beside its rows (compare.py --references), by their evaluate.py
# names, and each one's row name in RESULTS.md.
REFERENCES = {"apf": "APF", "planner": "path planner", "planner-depth": "path planner, depth map"}


def pool_reading(scenario: str, table: dict[str, dict], pool_training: dict[str, dict | None]) -> list[str]:
    """Shared against independent pools (SAC, on one scenario), by round-ups in training and evaluation."""
    shared, indep = pool_training.get("SAC"), pool_training.get("SAC independent")
    if shared is None or indep is None or "SAC independent" not in table or "SAC" not in table:
        return []
    lines = [f"- Shared vs independent pools (SAC, {scenario}): over the last 10% of training episodes the "
             f"swarm rounds up {100 * shared['success']:.0f}% (shared) vs {100 * indep['success']:.0f}% "
             f"(independent), with {shared['crashes']:.1f} vs {indep['crashes']:.1f} crashed drones an "
             f"episode; evaluated success {100 * table['SAC']['success_rate'][0]:.0f}% vs "
             f"{100 * table['SAC independent']['success_rate'][0]:.0f}%."]
    if (shared["team_return"] > indep["team_return"]) != (shared["success"] > indep["success"]):
        lines.append(f"  The team return ranks them the other way ({shared['team_return']:.0f} vs "
                     f"{indep['team_return']:.0f}): an episode that never rounds up runs to the step limit and "
                     "keeps collecting the capture radius's +100 for every drone inside it.")
    return lines


def reading(summaries: dict[str, dict[str, dict]], pool_training: dict[str, dict[str, dict | None]],
            total_steps: int) -> str:
    """`pool_training`: scenario -> SAC row name -> final_training of its runs."""
    lines = [f"- Budget: {total_steps:,} env steps per run, {100 * total_steps / PAPER_STEPS:.1f}% of the paper's "
             f"{PAPER_STEPS:,} (2000 episodes x 600 steps)."]
    for scenario, table in summaries.items():
        algos = {n: s for n, s in table.items() if n in ("SAC", "DDPG", "PPO")}
        if not algos:
            continue
        succ = {n: s["success_rate"][0] if s["success_rate"] else 0.0 for n, s in algos.items()}
        ranked = sorted(succ, key=lambda n: -succ[n])
        best = [n for n in ranked if succ[n] == succ[ranked[0]]]
        listing = ", ".join(f"{n} {100 * succ[n]:.0f}%" for n in ranked)
        if succ[ranked[0]] == 0:
            lines.append(f"- {scenario.capitalize()}: no learned method rounded up in any evaluation episode.")
        else:
            lines.append(f"- {scenario.capitalize()}: highest success rate {' and '.join(best)}; {listing}.")
        paper = {n: float(PAPER[scenario][n][4].rstrip("%")) / 100 for n in PAPER[scenario]}
        pairs = [(a, b) for i, a in enumerate(ranked) for b in ranked[i + 1:] if a in paper and b in paper]
        agree = sum(np.sign(succ[a] - succ[b]) == np.sign(paper[a] - paper[b]) for a, b in pairs)
        lines.append(f"  Success ordering: {agree} of {len(pairs)} method pairs ordered as in the paper (paper: "
                     + ", ".join(f"{n} {PAPER[scenario][n][4]}" for n in PAPER[scenario]) + "; a tie counts as "
                     "agreeing only where the paper ties too).")
        for label, key, low in (("lowest energy (mean specific thrust, hover 9.81)", "mean_specific_thrust", True),
                                ("fastest round-up (steps)", "efficiency_steps", True),
                                ("largest obstacle clearance (m)", "min_obstacle_clearance", False)):
            have = {n: s[key][0] for n, s in algos.items() if s[key] is not None}
            if have:
                pick = (min if low else max)(have, key=have.get)
                lines.append(f"  {label.capitalize()}: {pick} ({have[pick]:.2f}); "
                             + ", ".join(f"{n} {v:.2f}" for n, v in have.items() if n != pick) + ".")
        crashes = {n: s["crashes"][0] for n, s in table.items() if s["crashes"] is not None}
        if crashes:
            lines.append("  Crashed drones per evaluation episode (obstacle, drone and other contacts; of 5): "
                         + ", ".join(f"{n} {v:.1f}" for n, v in crashes.items()) + ".")
        for name in REFERENCES.values():
            if name in table:
                lines.append(f"  The {name} controller (no learning) rounds up in "
                             f"{100 * table[name]['success_rate'][0]:.0f}% of the episodes.")
    for scenario, table in summaries.items():
        lines += pool_reading(scenario, table, pool_training.get(scenario, {}))
    lines.append("- Longer SAC runs (1-2M steps, several seeds) and the measurements behind the learner's settings: "
                 "BENCHMARKS.md, \"Learning on the swarm task\" and \"Learning diagnostics\".")
    return "\n".join(lines) + "\n"


