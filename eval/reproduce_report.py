"""The reproduction's Markdown: ``table3.md`` (the paper's Table 3 beside ours) and ``report.md``."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from common.atomic import atomic_write
from eval.metrics import ENSEMBLE_HEADER, ensemble_cells
from eval.montecarlo import comparison_table
from eval.ocean_summary import sound_speed_markdown
from eval.scenario import Scenario

# Table 3 of the paper: slave → (average DR, max DR, average cooperative, max cooperative), metres.
PAPER_TABLE3: dict[str, tuple[float, float, float, float]] = {
    "slave1": (160.8, 314.1, 33.48, 65.15),
    "slave2": (167.8, 324.8, 25.14, 66.62),
    "slave3": (168.9, 336.8, 49.82, 142.2),
}
GOAL_AVG_M, GOAL_MAX_M = 12.0, 40.0


def _pm(entry: Mapping[str, Any], key: str) -> str:
    return f"{entry[key]:.1f} ± {entry[key + '_std']:.1f}"


def table3_markdown(metrics: Mapping[str, Any]) -> str:
    """Table 3 of the paper beside the reproduction (mean ± std over the noise seeds)."""
    methods = metrics["methods"]
    n = len(metrics["seeds"])
    lines = [
        "# Table 3: positioning error of DR and cooperative navigation (metres)",
        "",
        f"Paper beside this reproduction: mean ± std over {n} noise seeds of each run's average and maximum "
        "error over nodes 1..N; DR is dead reckoning alone, CN the on-board EKF with the trained CE policy "
        "(the same noise draws for both).  Beside them, not in the paper: CN's ensemble RMSE over the seeds and "
        "nodes, the posterior Cramér–Rao bound on it, their ratio and CN's lost tracks (docs/metrics.md).",
        "",
        "| Slave | DR avg paper | DR avg ours | DR max paper | DR max ours | CN avg paper | CN avg ours "
        "| CN max paper | CN max ours | CN RMSE ours | CN bound | CN RMSE / bound | CN lost tracks |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for slave, ce in methods["ce"]["slaves"].items():
        dr = methods["dr"]["slaves"][slave]
        paper = PAPER_TABLE3.get(slave, (float("nan"),) * 4)
        lines.append(
            f"| {slave} | {paper[0]:.1f} | {_pm(dr, 'avg_error_m')} | {paper[1]:.1f} | {_pm(dr, 'max_error_m')} | "
            f"{paper[2]:.2f} | {_pm(ce, 'avg_error_m')} | {paper[3]:.1f} | {_pm(ce, 'max_error_m')} | "
            f"{ce['rmse_m']:.1f} | {ce['pcrlb_rmse_m']:.1f} | {ce['rmse_over_bound']:.2f} | "
            f"{ce['lost_tracks']}/{ce['runs']} |"
        )
    return "\n".join(lines) + "\n"


def write_table3(metrics: Mapping[str, Any], path: Path) -> None:
    """Write ``table3.md`` atomically."""
    atomic_write(path, table3_markdown(metrics))


TARGETS_TEXT = (
    f"cenav's own accuracy targets: every slave's average error at most {GOAL_AVG_M:g} m and its maximum error "
    f"at most {GOAL_MAX_M:g} m (mean over the noise seeds).  The paper states no such targets; its own "
    "figures are the Table 3 below."
)


def paired(metrics: Mapping[str, Any], a: str, b: str, slave: str, metric: str = "avg_error_m") -> Mapping[str, Any] | None:
    """The comparison of ``a`` against ``b`` (a − b) on ``slave``, flipped if stored as b − a; None if absent."""
    flip = {"better": "worse", "worse": "better", "tie": "tie"}
    for c in metrics.get("comparisons", []):
        if c["slave"] != slave or c["metric"] != metric:
            continue
        if (c["a"], c["b"]) == (a, b):
            return c
        if (c["a"], c["b"]) == (b, a):
            mean = c["mean_difference_m"]
            low, high = c["ci95_m"]
            return {
                **c, "a": a, "b": b, "mean_difference_m": None if mean is None else -mean,
                "ci95_m": [None if high is None else -high, None if low is None else -low], "verdict": flip[c["verdict"]],
            }  # fmt: skip
    return None


def _against(metrics: Mapping[str, Any], slave: str, other: str) -> str:
    """``"better than zigzag (−1.2 m, 95 % interval [−2.0, −0.4])"``: the paired verdict of ce against ``other``."""
    c = paired(metrics, "ce", other, slave)
    value = metrics["methods"][other]["slaves"][slave]["avg_error_m"]
    if c is None or c["mean_difference_m"] is None or None in c["ci95_m"]:
        return f"{other} {value:.1f} m (no paired interval)"
    word = {"better": "better than", "worse": "worse than", "tie": "no significant difference from"}[c["verdict"]]
    low, high = c["ci95_m"]
    return f"{word} {other} {value:.1f} m (paired difference {c['mean_difference_m']:+.1f} m, interval [{low:+.1f}, {high:+.1f}])"


def goal_lines(metrics: Mapping[str, Any]) -> list[str]:
    """One line per slave: ce against cenav's own targets, and its paired verdict against each baseline.

    "Better" is said only where the paired 95 % interval of the difference (common random numbers) lies
    below 0.
    """
    methods = metrics["methods"]
    out = []
    for slave, ce in methods["ce"]["slaves"].items():
        ok = ce["avg_error_m"] <= GOAL_AVG_M and ce["max_error_m"] <= GOAL_MAX_M
        baselines = [m for m in ("straight", "zigzag", "random") if m in methods]
        out.append(
            f"- {slave}: average {ce['avg_error_m']:.1f} m (cenav's target ≤ {GOAL_AVG_M:g}), maximum {ce['max_error_m']:.1f} m "
            f"(cenav's target ≤ {GOAL_MAX_M:g}) — {'met' if ok else 'NOT met'}; "
            + "; ".join(_against(metrics, slave, m) for m in baselines)
        )
    return out


def _methods_table(metrics: Mapping[str, Any]) -> str:
    lines = [
        f"| method | slave | avg error (m) | max error (m) | RMS error (m) | PCRLB (m) | {ENSEMBLE_HEADER} | lost tracks |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for method, data in metrics["methods"].items():
        for slave, e in data["slaves"].items():
            lines.append(
                f"| {method} | {slave} | {_pm(e, 'avg_error_m')} | {_pm(e, 'max_error_m')} | {_pm(e, 'rms_error_m')} "
                f"| {e['pcrlb_m']:.1f} | {ensemble_cells(e)} | {e['lost_tracks']}/{e['runs']} |"
            )
    return "\n".join(lines)


def _stop(run: Mapping[str, Any]) -> str:
    """How a training run stopped (the stop rule whether or not its policy is feasible)."""
    met = run.get("stop_rule_met")
    return "stop rule" if (run["converged"] if met is None else met) else "iteration cap"


def _feasible(run: Mapping[str, Any]) -> str:
    """``yes``, or ``NO`` with the verdict's outcome (``training.feasibility``)."""
    verdict = run.get("feasibility") or {}
    if run["feasible"]:
        return "yes"
    return f"NO ({verdict['outcome']}, {verdict['largest_violation_m']:.3g} m)" if verdict else "NO"


def _training_table(block: Mapping[str, Any]) -> str:
    lines = [
        "| training seed | iterations | stop | feasible | final η | greedy angle cost | greedy distance cost | visited states |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in block["runs"]:
        mark = " (evaluated)" if r["seed"] == block["evaluated_seed"] else ""
        lines.append(
            f"| {r['seed']}{mark} | {r['iterations']} | {_stop(r)} | {_feasible(r)} | "
            f"{r['final_eta']:.6g} | {r['greedy_angle_cost']:.6g} | {r['greedy_distance_cost']:.6g} | "
            f"{r['visited_states']} |"
        )
    return "\n".join(lines)


def report_markdown(
    metrics: Mapping[str, Any], figures: Mapping[str, Path], out_dir: Path, scenario: Scenario | None = None
) -> str:
    """The report: what ran, training, the plan, navigation accuracy, every figure embedded (the sound-speed
    profile, figure ``sound_speed``, with ``scenario``'s ray-mean speeds where both are given)."""
    rep = metrics["reproduce"]
    train = rep["training"]
    fig = {k: Path(v).relative_to(out_dir).as_posix() for k, v in figures.items()}
    stage = ", ".join(f"{k} at {v:.0f} s" for k, v in rep["stage_seconds"].items())
    mem = rep["peak_memory_mib"]
    parts = [
        "# cenav reproduction of “Cooperative Navigation Based on Cross Entropy: Dual Leaders”",
        "",
        f"Scenario `{metrics['scenario']}`, {len(metrics['seeds'])} noise seeds, "
        f"{len(train['runs'])} training seeds (batched).  Wall time {rep['total_seconds']:.0f} s (stages, partly at "
        f"once, done: {stage}); "
        f"peak memory {mem['this_process']:.0f} MiB in this process, {mem['largest_child']:.0f} MiB in its largest "
        "child (the training process or an evaluation worker).",
        "",
        f"Trained variant **{rep['variant']['name']}**: {rep['variant']['summary']}.",
        "",
        "## Accuracy against cenav's own targets (mean over noise seeds)",
        "",
        TARGETS_TEXT,
        "",
        *goal_lines(metrics),
        "",
        "## Table 3",
        "",
        table3_markdown(metrics).split("\n", 2)[2],
        "## Training",
        "",
        f"{train['converged_with_zero_distance_cost']} of {len(train['runs'])} training seeds met the stop rule "
        f"(|η_m − η_(m−1)| ≤ 1 for 10 iterations) with a greedy policy that keeps every master–slave range in "
        f"[100, 700] m; mean iteration {train['mean_iteration_ms']:.1f} ms for the batch.",
        "",
        _training_table(train),
        "",
        f"![Fig. 6]({fig['fig06']})",
        "",
        f"![Fig. 7]({fig['fig07']})",
        "",
    ]
    ref = rep.get("reference_table2")
    if ref:
        ce_ref = metrics["methods"].get("ce_table2", {}).get("slaves", {})
        accuracy = "; ".join(f"{s} avg {e['avg_error_m']:.1f} m, max {e['max_error_m']:.1f} m" for s, e in ce_ref.items())
        parts += [
            "### The paper's method read literally (`table2`)",
            "",
            f"{ref['converged_with_zero_distance_cost']} of {len(ref['runs'])} seeds met the stop rule with distance "
            f"cost 0 ({ref['iterations']} iterations, {ref['seconds']:.0f} s; at most "
            f"{rep.get('reference_max_iterations') or ref['iterations']}).  Evaluated as `ce_table2`: {accuracy}.",
            "",
            _training_table(ref),
            "",
        ]
    parts += [
        "## The trained plan",
        "",
        f"Greedy policy rolled out on the planned positions (numpy planner and torch rollout agree: "
        f"{rep['greedy_plan_check']}).",
        "",
        f"![Fig. 8]({fig['fig08']})",
        "",
        f"![Fig. 9]({fig['fig09']})",
        "",
        f"![Fig. 10]({fig['fig10']})",
        "",
        f"![Fig. 11]({fig['fig11']})",
        "",
        "## Navigation",
        "",
        f"![Fig. 12]({fig['fig12']})",
        "",
        f"![Fig. 13]({fig['fig13']})",
        "",
        f"![Fig. 14]({fig['fig14']})",
        "",
    ]
    if scenario is not None and "sound_speed" in fig:
        parts += [sound_speed_markdown(scenario, fig["sound_speed"]).strip(), ""]
    parts += [
        "## Every method",
        "",
        _methods_table(metrics),
        comparison_table(metrics, involving="ce"),
        f"![methods]({fig['methods']})",
        "",
    ]
    return "\n".join(parts)


def write_report(
    metrics: Mapping[str, Any], figures: Mapping[str, Path], out_dir: Path, scenario: Scenario | None = None
) -> None:
    """Write ``report.md`` into ``out_dir`` atomically."""
    atomic_write(out_dir / "report.md", report_markdown(metrics, figures, out_dir, scenario))
