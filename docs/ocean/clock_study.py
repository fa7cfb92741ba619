"""Clock drift with and without clock states in the slaves' filter (docs/ocean/clocks.md).

Usage: python docs/ocean/clock_study.py SEEDS SCENARIO [SCENARIO ...] [--method M] [--drifts PPM,...]
       [--offset-ms MS] [--figure FILE.png] [--set KEY=VALUE ...]

(a SCENARIO is a TOML file or an embedded name; ``--set`` applies to every one, and the priors
``filter.clock_offset_std_s`` and ``filter.clock_drift_std_ppm`` to the filters that have those states).

Every slave's modem clock gets the same drift (``channel.clock_drift_ppm``), first with no offset and then
with a fixed offset (``channel.clock_offsets_s``); the masters' clocks stay synchronised.  Each case runs
``METHOD`` (default ``fim``) on the same seeds with ``filter.clock = "none"``, ``"offset"`` and
``"offset-drift"`` (common random numbers: one seed draws the same noise for every filter and case).

Prints, per scenario, case and filter, the RMS position error over the nodes (mean over slaves and seeds), the paired
difference "none − filter" with its 95 % bootstrap CI, the clock states' final error and their NEES (mean
over slaves and seeds; a consistent filter gives its state count), and writes the figure (RMS error
against drift, one line per filter and offset, one panel per scenario).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.cores.inproc import InProcessLink
from agents.cores.mission import build_mission_cores
from agents.estimation.clock import ClockRangeEkf
from channel.acoustic.factory import make_channel
from channel.coordinator import Coordinator
from eval.methods import make_method
from eval.metrics import by_agent, position_errors_m
from eval.mission import agent_mission, plan_for
from eval.scenario import Scenario, load_scenario, with_overrides
from eval.stats import paired_difference_ci

if TYPE_CHECKING:
    from matplotlib.axes import Axes

FILTERS = ("none", "offset", "offset-drift")
PRIOR_KEYS = ("filter.clock_offset_std_s", "filter.clock_drift_std_ppm")
Overrides = Sequence[tuple[str, Any]]


@dataclass(frozen=True)
class Run:
    """One mission's outcome, per slave.

    Attributes:
        rms_m: RMS position error over the nodes, metres.
        offset_error_ms: Final offset estimate minus the truth, ms (NaN without clock states).
        drift_error_ppm: Final drift estimate minus the truth, ppm (NaN without a drift state).
        nees: Final NEES of the clock states (NaN without clock states).
    """

    rms_m: np.ndarray
    offset_error_ms: np.ndarray
    drift_error_ppm: np.ndarray
    nees: np.ndarray


def clock_case(
    base: Scenario, offset_s: float, drift_ppm: float, clock: str, priors: Overrides = ()
) -> Scenario:
    """``base`` with every slave's clock offset and drift, and the filter's clock model with those of the
    ``priors`` (``filter.clock_*`` overrides) that it has."""
    slaves = [s.name for s in base.slaves]
    keys = {"none": (), "offset": ("filter.clock_offset_std_s",)}.get(clock, PRIOR_KEYS)
    return with_overrides(
        base,
        [
            ("channel.clock_offsets_s", {name: offset_s for name in slaves} if offset_s else {}),
            ("channel.clock_drift_ppm", {name: drift_ppm for name in slaves} if drift_ppm else {}),
            ("filter.clock", clock),
            *((k, v) for k, v in priors if k in keys),
        ],
    )


def clock_errors(filt: object, offset_s: float, drift_ppm: float) -> tuple[float, float, float]:
    """(offset error in ms, drift error in ppm, NEES of the clock states) of a slave's final filter."""
    if not isinstance(filt, ClockRangeEkf):
        return np.nan, np.nan, np.nan
    error = np.array([filt.clock_offset_s - offset_s, filt.clock_drift_ppm - drift_ppm])
    drift = filt.model == "offset-drift"
    error = error if drift else error[:1]
    nees = float(error @ np.linalg.solve(filt.clock_covariance, error))
    return error[0] * 1e3, error[1] if drift else np.nan, nees


def run(scenario: Scenario, method_name: str, seed: int, offset_s: float, drift_ppm: float) -> Run:
    """One mission of ``scenario`` in this process, keeping the slaves' final filters."""
    method = make_method(method_name, scenario)
    mission = agent_mission(scenario)
    cores = build_mission_cores(mission, method, seed, plan_for(mission, method, seed))
    channel = make_channel(scenario.channel, seed, scenario.environment.sound_speed)
    records = Coordinator(InProcessLink(cores), channel, scenario.mission.steps, scenario.mission.dt).run()
    rows = by_agent(records)
    slaves = [s.name for s in scenario.slaves]
    rms = np.array([np.sqrt(np.mean(position_errors_m(rows[name]) ** 2)) for name in slaves])
    clocks = np.array([clock_errors(cores[name].filter, offset_s, drift_ppm) for name in slaves])  # type: ignore[attr-defined]
    return Run(rms, clocks[:, 0], clocks[:, 1], clocks[:, 2])


def study(
    base: Scenario, seeds: int, method: str, cases: list[tuple[float, float]], priors: Overrides = ()
) -> dict[tuple, list[Run]]:
    """Every (offset, drift) case with every filter, over ``seeds`` seeds."""
    out: dict[tuple, list[Run]] = {}
    for offset_s, drift_ppm in cases:
        for clock in FILTERS:
            scenario = clock_case(base, offset_s, drift_ppm, clock, priors)
            out[offset_s, drift_ppm, clock] = [
                run(scenario, method, s, offset_s, drift_ppm) for s in range(seeds)
            ]
    return out


def print_tables(results: dict[tuple, list[Run]], title: str) -> None:
    """The markdown table of docs/ocean/clocks.md."""
    print(f"\n{title}\n")
    print(
        "| offset (ms) | drift (ppm) | filter | RMS error (m) | none − filter (m) [95 % CI] "
        "| offset error (ms) | drift error (ppm) | clock NEES |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for (offset_s, drift_ppm, clock), runs in results.items():
        rms = np.array([r.rms_m.mean() for r in runs])  # per seed: mean over slaves
        plain = np.array([r.rms_m.mean() for r in results[offset_s, drift_ppm, "none"]])
        if clock == "none":
            paired = "—"
        else:
            mean, low, high = paired_difference_ci(plain, rms)
            paired = f"{mean:+.2f} [{low:+.2f}, {high:+.2f}]"
        cells = [
            np.concatenate([getattr(r, k) for r in runs])
            for k in ("offset_error_ms", "drift_error_ppm", "nees")
        ]
        ob, db, nees = (
            "—" if np.all(np.isnan(c)) else f"{np.nanmean(np.abs(c)) if i < 2 else np.nanmean(c):.2f}"
            for i, c in enumerate(cells)
        )
        print(
            f"| {offset_s * 1e3:g} | {drift_ppm:g} | {clock} | {rms.mean():.2f} | {paired} | {ob} | {db} | {nees} |"
        )


def figure(panels: dict[str, dict[tuple, list[Run]]], path: str, method: str, seeds: int) -> None:
    """RMS error against drift, one line per filter and offset, one panel per scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2), squeeze=False)
    for ax, (title, results) in zip(axes[0], panels.items(), strict=True):
        _panel(ax, results, f"{title}: {method} masters, {seeds} seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _panel(ax: Axes, results: dict[tuple, list[Run]], title: str) -> None:
    """One scenario: a colour and marker per filter, solid without offset and dashed with it."""
    offsets = sorted({k[0] for k in results})
    styles = {"none": ("tab:blue", "o"), "offset": ("tab:orange", "s"), "offset-drift": ("tab:green", "^")}
    for offset_s in offsets:
        for clock in FILTERS:
            keys = sorted(k for k in results if k[0] == offset_s and k[2] == clock)
            drifts = [k[1] for k in keys]
            rms = [np.mean([r.rms_m.mean() for r in results[k]]) for k in keys]
            colour, marker = styles[clock]
            ax.plot(
                drifts,
                rms,
                color=colour,
                marker=marker,
                linestyle="-" if offset_s == 0 else "--",
                label=f"filter.clock = {clock}, offset {offset_s * 1e3:g} ms",
            )
    ax.set_xlabel("slaves' clock drift (ppm)")
    ax.set_ylabel("RMS position error (m), mean over slaves")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def _number(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("seeds", type=int)
    parser.add_argument("scenarios", nargs="+")
    parser.add_argument("--method", default="fim")
    parser.add_argument("--drifts", default="0,1,2,5,10", help="drifts of every slave's clock, ppm")
    parser.add_argument(
        "--offset-ms", type=float, default=2.0, help="the fixed offset of the second series, ms"
    )
    parser.add_argument("--figure", default="", help="write the figure here (PNG)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a scenario override")
    args = parser.parse_args()
    given = [(k, _number(v)) for k, _, v in (a.partition("=") for a in args.set)]
    overrides = [(k, v) for k, v in given if k not in PRIOR_KEYS]
    priors = [(k, v) for k, v in given if k in PRIOR_KEYS]
    drifts = [float(v) for v in args.drifts.split(",")]
    cases = [(offset_ms * 1e-3, d) for offset_ms in (0.0, args.offset_ms) for d in drifts]
    panels = {}
    for name in args.scenarios:
        base = with_overrides(load_scenario(name), overrides)
        title = f"{base.name} ({len(base.masters)} masters)"
        panels[title] = study(base, args.seeds, args.method, cases, priors)
        print_tables(panels[title], f"{title}, {args.method} masters, {args.seeds} seeds")
    if args.figure:
        figure(panels, args.figure, args.method, args.seeds)


if __name__ == "__main__":
    main()
