"""``cenav run SCENARIO [--method M | --policy FILE] [--seed S] [--mode inproc|distributed] --out DIR``."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from eval.commands.args import (
    add_force_option,
    check_policy_geometry,
    endpoint_arg,
    existing_file,
    out_dir,
    run_id_arg,
    seed_int,
)
from eval.commands.export import output_file

#: The bar of ``cenav run`` appears once a mission has run this long (wall seconds): short ones print none.
PROGRESS_DELAY_S = 2.0


def register(sub: Any) -> None:
    """Add the ``run`` command."""
    p = sub.add_parser("run", help="run one mission and write its trace, metrics and a trajectory plot")
    p.add_argument("scenario", help="embedded scenario name (paper) or scenario TOML file")
    p.add_argument(
        "--method",
        help="dr, straight, zigzag, random, ce or a registered planner (default straight; ce with --policy)",
    )
    p.add_argument("--policy", type=existing_file, help="trained policy for the ce method")
    add_force_option(p)
    p.add_argument("--seed", type=seed_int, help="root seed (default: the scenario's seed)")
    p.add_argument(
        "--mode",
        choices=("inproc", "distributed"),
        default="inproc",
        help="inproc: one process; distributed: one process per agent over Zenoh",
    )
    p.add_argument(
        "--listen",
        type=endpoint_arg,
        help="distributed: the coordinator's endpoint (default tcp/127.0.0.1 on a free port)",
    )
    p.add_argument("--run-id", type=run_id_arg, help="distributed: the run id in every key (default: random)")
    p.add_argument("--out", type=out_dir, required=True, help="output directory")
    p.add_argument(
        "--record",
        type=output_file,
        metavar="FILE.mcap",
        help="also write the mission as MCAP (extra cenav[ros])",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="no progress bar (shown on stderr for long missions)"
    )
    from eval.interop.ros2_options import add_ros2_options

    add_ros2_options(p)
    p.set_defaults(func=run)


def _write(result: Any, out: Path, uses_ranges: bool, figure: bool = True) -> dict[str, Any]:
    """Write trace.csv, deliveries.csv, metrics.json and (``figure``) trajectories.png (with a depth panel
    where the depths differ) and, where the water has a sound-speed profile, sound_speed.png, each atomically.

    A failed or interrupted run saves its data without the figure: drawing it means importing matplotlib,
    seconds on a busy machine, between the user's Ctrl-C and the exit.
    """
    from eval.metrics import run_metrics
    from eval.results import run_file
    from eval.trace_io import write_deliveries, write_trace
    from training.results import write_json

    sc = result.scenario
    roles = {m.name: "master" for m in sc.masters} | {s.name: "slave" for s in sc.slaves}
    write_trace(result.records, roles, out / "trace.csv")
    write_deliveries(result.deliveries, out / "deliveries.csv")
    slaves = run_metrics(result.records, sc, uses_ranges, result.deliveries)
    metrics = {"scenario": sc.name, "seeds": [result.seed], "methods": {result.method: {"slaves": slaves}}}
    write_json(out / "metrics.json", run_file(metrics))
    if not figure:
        return metrics
    from eval.ocean_plots import plot_sound_speed
    from eval.ocean_summary import SOUND_SPEED_FIGURE, depth_series, has_profile
    from eval.plots import plot_trajectories

    plot_trajectories(
        result.records,
        [m.name for m in sc.masters],
        [s.name for s in sc.slaves],
        f"{sc.name}: {result.method}, seed {result.seed}",
        out / "trajectories.png",
        depth_series(sc),
    )
    if has_profile(sc):
        plot_sound_speed(sc, out / SOUND_SPEED_FIGURE)
    return metrics


def _note_foreign_traffic(out: Path) -> None:
    """Say so when the run's processes rejected messages (the result is unaffected: they were dropped)."""
    from channel.transport.wire import describe_foreign_traffic

    try:
        summary = json.loads((out / "distributed.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    note = describe_foreign_traffic(summary.get("foreign_traffic") or {})
    if note:
        print(f"note: {note}; the results are unaffected (see {out}/distributed.json)")


def run(args: argparse.Namespace) -> int:
    """Run the mission; write trace.csv, deliveries.csv, metrics.json, trajectories.png and mission.html."""
    from common.errors import BadInput
    from eval.methods import TRAINED, WITH_POLICY, make_method
    from eval.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    check_policy_geometry(args.policy, scenario, args.force)
    if args.method and args.policy and args.method not in TRAINED:
        raise BadInput(
            f"--policy: only the {' and '.join(TRAINED)} methods take a policy (got --method {args.method})"
        )
    name = args.method or (WITH_POLICY[0] if args.policy else "straight")
    seed = scenario.seed if args.seed is None else args.seed
    args.out.mkdir(parents=True, exist_ok=True)
    method = make_method(name, scenario, args.policy)  # a bad method or policy exits 2 before anything runs
    if args.record is not None:
        from eval.interop import require

        require(what="--record")  # before the run, not after it
    from eval.interop.live import ros2_sink
    from eval.interop.ros2_options import check_ros2_args

    check_ros2_args(args)
    with ros2_sink(args) as ros2:
        return _run(args, scenario, method, name, seed, ros2)


def _run(args: argparse.Namespace, scenario: Any, method: Any, name: str, seed: int, ros2: Any) -> int:
    """The mission of ``run``, its files, and (``ros2``) its ROS 2 topics."""
    from common.errors import Interrupted, RunFailed
    from eval.mission import run_inproc

    if args.mode == "distributed":
        from eval.distributed import DistributedOptions, run_distributed

        options = DistributedOptions(listen=args.listen, run_id=args.run_id)
        try:
            with mission_bar(scenario, not args.no_progress) as on_tick:
                result = run_distributed(
                    scenario, name, seed, args.out, args.policy, options=options, on_tick=on_tick
                )
        except RunFailed as exc:
            if exc.partial is not None:
                _write(exc.partial, args.out, method.uses_ranges, figure=False)
                raise RunFailed(f"{exc} (partial trace saved in {args.out})") from None
            raise
        except Interrupted as exc:  # Ctrl-C: keep what ran, in the same place as a finished run's files
            if exc.partial is not None:
                _write(exc.partial, args.out, method.uses_ranges, figure=False)
                print(f"cenav: partial trace saved in {args.out}", file=sys.stderr)
            raise
        _note_foreign_traffic(args.out)
    elif ros2 is not None:
        from eval.interop.live import run_inproc_live

        with mission_bar(scenario, not args.no_progress) as on_tick:
            result = run_inproc_live(scenario, method, seed, ros2, on_tick)
    else:
        with mission_bar(scenario, not args.no_progress) as on_tick:
            result = run_inproc(scenario, method, seed, on_tick)
    metrics = _write(result, args.out, method.uses_ranges)
    for slave, m in metrics["methods"][name]["slaves"].items():
        print(
            f"{slave}: avg {m['avg_error_m']:.1f} m, max {m['max_error_m']:.1f} m, "
            f"RMS {m['rms_error_m']:.1f} m, "
            f"bound {m['pcrlb_m']:.1f} m (DR avg {m['dr_avg_error_m']:.1f} m)"
        )
    _warn_lost_tracks(metrics["methods"][name]["slaves"])
    from eval.interop.run_data import from_result
    from eval.interop.viewer import write_viewer

    roles = {m.name: "master" for m in scenario.masters} | {s.name: "slave" for s in scenario.slaves}
    run_data = from_result(result.records, result.deliveries, roles, f"{scenario.name}: {name}, seed {seed}")
    write_viewer(run_data, args.out / "mission.html", scenario)
    from eval.ocean_summary import SOUND_SPEED_FIGURE, has_profile

    profile = f", {SOUND_SPEED_FIGURE}" if has_profile(scenario) else ""
    files = f"trace.csv, deliveries.csv, metrics.json, trajectories.png{profile}, mission.html"
    print(f"wrote {args.out}/{files}")
    if args.record is not None:
        from eval.commands.export import export_mcap

        print(export_mcap(run_data, args.record))
    if ros2 is not None and args.mode == "distributed":  # its records came at the end: publish them now
        from eval.interop.ros_messages import mission_messages

        ros2(mission_messages(run_data))
    if ros2 is not None:
        print(f"published the mission as ROS 2 topics /cenav/... on domain {args.ros2}")
    return 0


@contextmanager
def mission_bar(scenario: Any, enabled: bool) -> Iterator[Callable[[float], None]]:
    """A progress bar on stderr in simulated seconds (t = k·Δt up to N·Δt), shown once the mission has run
    ``PROGRESS_DELAY_S``; yields what to call at each node tick with its simulated time.

    The same bar follows every mode: in process (``run_inproc`` and ``--ros2``'s ``run_inproc_live`` call it
    at each tick), and distributed, where the launcher calls it at each ``tick`` event of the coordinator,
    the process that owns simulated time (the bar's clock then includes the processes' start-up).
    """
    from tqdm import tqdm

    total_s = scenario.mission.steps * scenario.mission.dt
    with tqdm(
        total=total_s, desc="mission", unit="s", delay=PROGRESS_DELAY_S, disable=not enabled, file=sys.stderr,
        bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} simulated s [{elapsed}<{remaining}]",
    ) as bar:  # fmt: skip

        def on_tick(time_s: float) -> None:
            bar.update(time_s - bar.n)

        yield on_tick


def _warn_lost_tracks(slaves: dict[str, Any]) -> None:
    """One warning line on stderr per slave whose track was lost (``eval.metrics.track_lost``)."""
    from eval.metrics import lost_slaves

    for slave in lost_slaves(slaves):
        m = slaves[slave]
        print(
            f"warning: {slave}: track lost (avg error {m['avg_error_m']:.1f} m against dead reckoning's "
            f"{m['dr_avg_error_m']:.1f} m; NEES over the last third {m['nees_tail']:.1f}; docs/metrics.md)",
            file=sys.stderr,
        )
