"""``cenav generalise`` (``eval.generalisation``): the verdicts, the win counts, resuming, bad input."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from eval import generalisation as g
from tests.conftest import run_cli

BENCH = g.Benchmark(generator_seed=1, count=3, seeds=6, methods=("straight", "zigzag", "fim"), baselines=("straight", "zigzag"))


def _cell(name: str, straight: list[float], zigzag: list[float], fim: list[float], lost: int = 0) -> dict[str, Any]:
    def runs(v: list[float], extra: float, lost_tracks: int = 0) -> dict[str, Any]:
        return {"fleet_mean_m": v, "worst_slave_m": [x + extra for x in v], "lost_tracks": lost_tracks}

    fleet = {"masters": 1, "slaves": 2, "channel": "ideal", "paths": ["straight"], "spread_m": 500.0}
    return {"name": name, "fleet": fleet, "training": None,
            "methods": {"straight": runs(straight, 1.0, 2), "zigzag": runs(zigzag, 5.0), "fim": runs(fim, 3.0, lost)}}


def test_a_fleet_is_won_lost_or_tied_against_its_best_baseline() -> None:
    base = [10.0, 11.0, 12.0, 10.5, 11.5, 12.5]
    win = _cell("a", base, [b + 3 for b in base], [b - 2 + 0.1 * i for i, b in enumerate(base)])
    loss = _cell("b", [b + 5 for b in base], base, [b + 1 for b in base], lost=1)
    tie = _cell("c", base, [b + 9 for b in base], [b + (-1) ** i for i, b in enumerate(base)])
    fleet = [g.compare(c, "fim", BENCH.baselines, "fleet_mean_m") for c in (win, loss, tie)]
    assert [f["verdict"] for f in fleet] == ["win", "loss", "tie"]
    assert [f["best"] for f in fleet] == ["straight", "zigzag", "straight"]
    assert fleet[0]["difference_m"][0] == pytest.approx(np.mean([-2 + 0.1 * i for i in range(6)]))
    # the worst slave picks its own best baseline: straight's worst slave is 1 m above its mean, zigzag's 5
    assert g.compare(loss, "fim", BENCH.baselines, "worst_slave_m")["best"] == "zigzag"
    summary = g.summarise([win, loss, tie], BENCH)
    row = summary["per_method"]["fim"]
    assert row["fleet_mean"] == {"win": 1, "tie": 1, "loss": 1} and row["fleet_mean_win_rate"] == pytest.approx(1 / 3)
    assert row["lost_tracks"] == 1 and row["best_baseline_lost_tracks"] == 2 + 0 + 2  # straight, zigzag, straight
    assert "fim" in g.markdown(summary) and list(summary["per_method"]) == ["fim"]


def test_a_stopped_benchmark_resumes_and_a_variant_measures_only_its_own_method(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    measured: list[tuple[str, tuple[str, ...]]] = []
    errors = {"straight": [1.0, 2.0], "zigzag": [2.0, 3.0], "fim": [0.5, 1.5]}

    def fake(scenario: Any, methods: Any, bench: g.Benchmark, out: Path, pool: Any) -> tuple[dict[str, Any], None]:
        measured.append((scenario.name, tuple(methods)))
        window = {"outside": 0, "outside_m": 0.0, "min_range_m": 100.0, "max_range_m": 200.0}
        runs = {m: {"fleet_mean_m": errors[m], "worst_slave_m": errors[m], "lost_tracks": 0, "window": window}
                for m in methods}  # fmt: skip
        return runs, None

    monkeypatch.setattr(g, "measure_methods", fake)
    every = ("straight", "zigzag", "fim")
    first = g.run_benchmark(g.Benchmark(4, 2, 6, BENCH.methods, BENCH.baselines), tmp_path, progress=False)
    assert measured == [("fleet-4-000", every), ("fleet-4-001", every)]
    again = g.run_benchmark(g.Benchmark(4, 3, 6, BENCH.methods, BENCH.baselines), tmp_path, progress=False)
    assert measured[2:] == [("fleet-4-002", every)]  # only the new fleet
    assert again[:2] == first
    variant = g.Benchmark(4, 3, 6, BENCH.methods, BENCH.baselines, overrides=(("planner.fim.horizon", 1),))
    g.run_benchmark(variant, tmp_path, progress=False)
    assert measured[3:] == [(f"fleet-4-00{i}", ("fim",)) for i in range(3)]  # the baselines are kept
    g.run_benchmark(g.Benchmark(4, 3, 6, BENCH.methods, BENCH.baselines), tmp_path, progress=False)
    assert len(measured) == 6  # the default fim is still there beside the variant
    g.run_benchmark(g.Benchmark(4, 1, 7, BENCH.methods, BENCH.baselines), tmp_path, progress=False)
    assert measured[-1] == ("fleet-4-000", every)  # other seeds: measured again
    assert (tmp_path / "scenarios" / "fleet-4-002.toml").is_file()
    paths = g.write_outputs(g.summarise(again, BENCH), tmp_path)
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)


def test_a_methods_key_holds_its_own_planner_table_only() -> None:
    from eval.fleets import FleetRanges, generate_fleet
    from eval.scenario import with_overrides

    fleet = generate_fleet(3, 0, FleetRanges())
    varied = with_overrides(fleet, [("planner.fim.horizon", 1)])
    assert g.method_key(fleet, "straight", 10) == g.method_key(varied, "straight", 10)
    assert g.method_key(fleet, "fim", 10) != g.method_key(varied, "fim", 10)
    assert g.method_key(fleet, "fim", 10) != g.method_key(fleet, "fim", 11)
    assert g.method_key(varied, "fim", 10)["scenario"]["planner"]["fim"]["horizon"] == 1
    assert "fim" not in g.method_key(varied, "zigzag", 10)["scenario"]["planner"]
    noisier = with_overrides(fleet, [("noise.range_std_m", 20.0)])
    assert g.method_key(fleet, "straight", 10) != g.method_key(noisier, "straight", 10)


def test_a_method_breaks_the_window_only_where_straight_or_zigzag_keeps_it() -> None:
    def cell(fim: int, straight: int, zigzag: int | None) -> dict[str, Any]:
        runs = {"fim": {"window": {"outside": fim}}, "straight": {"window": {"outside": straight}}}
        if zigzag is not None:
            runs["zigzag"] = {"window": {"outside": zigzag}}
        return {"methods": runs}

    assert g.breaks_window(cell(3, 0, 5), "fim")
    assert g.breaks_window(cell(3, 4, 0), "fim")
    assert not g.breaks_window(cell(3, 4, 5), "fim")  # no reference keeps it: the fleet outgrew the window
    assert not g.breaks_window(cell(0, 0, 0), "fim")
    assert not g.breaks_window(cell(2, 1, None), "fim")


def test_plan_window_counts_the_ranges_outside() -> None:
    from eval.fleets import FleetRanges, generate_fleet
    from eval.scenario import with_overrides

    fleet = generate_fleet(3, 0, FleetRanges())
    wide = with_overrides(fleet, [("cost.r_min_m", 0.0), ("cost.r_fit_m", 1e6)])
    window = g.plan_window(wide, "straight")
    assert window["outside"] == 0 and window["outside_m"] == 0.0
    assert 0.0 < window["min_range_m"] <= window["max_range_m"]
    low = window["min_range_m"] + 0.5 * (window["max_range_m"] - window["min_range_m"])
    narrow = with_overrides(fleet, [("cost.r_min_m", 0.0), ("cost.r_fit_m", low)])
    cut = g.plan_window(narrow, "straight")
    assert cut["outside"] > 0 and cut["outside_m"] > 0.0 and cut["max_range_m"] == window["max_range_m"]


def test_bad_options_are_one_line(tmp_path: Path) -> None:
    for args in (["--seeds", "1"], ["--count", "0"], ["--methods", "straight,zigzag"], ["--set", "planner.fim.penalty"],
                 ["--set", "planner.fim.penalty=1,2"], ["--set", "planner.fim.nonsense=1", "--count", "1"],
                 ["--executor", "ray://h:1"], ["--executor", "dask://127.0.0.1:9", "--count", "1"]):  # fmt: skip
        done = run_cli("generalise", "--generator-seed", "1", *args, "--out", str(tmp_path))
        lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
        assert done.returncode == 2 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr


DEPTHS = """
name = "depths"
seed = 5

[mission]
steps = 8
dt = 10.0

[[slaves]]
name = "s1"
start = [300.0, 400.0]
heading_deg = 30.0
speed = 2.0
path = {{ kind = "straight" }}
depth_m = {s1}

[[slaves]]
name = "s2"
start = [-200.0, 150.0]
heading_deg = 30.0
speed = 2.0
path = {{ kind = "straight" }}
depth_m = {s2}

[[masters]]
name = "m1"
start = [0.0, 0.0]
heading_deg = 30.0
speed = 2.0
depth_m = {m1}

[[masters]]
name = "m2"
start = [100.0, -100.0]
heading_deg = 30.0
speed = 2.0
depth_m = {m2}

[cost]
r_min_m = 260.0
r_fit_m = 540.0
"""

STARTS_M = {"m1": (0.0, 0.0), "m2": (100.0, -100.0), "s1": (300.0, 400.0), "s2": (-200.0, 150.0)}


def _depth_scenario(tmp_path: Path, **depths_m: float) -> Any:
    from eval.scenario import load_scenario

    path = tmp_path / f"depths-{'-'.join(f'{v:g}' for v in depths_m.values())}.toml"
    path.write_text(DEPTHS.format(**depths_m), encoding="utf-8")
    return load_scenario(path)


def _expected_window(depths_m: dict[str, float], steps: int, low_m: float, high_m: float) -> dict[str, float]:
    """Every vehicle on one straight course at one speed: each pair keeps its launch offset, so each of the
    ``steps`` cycles sees the same (M, S) slant ranges, hypot(launch offset, depth difference)."""
    ranges = np.array([
        [np.hypot(np.hypot(STARTS_M[m][0] - STARTS_M[s][0], STARTS_M[m][1] - STARTS_M[s][1]), depths_m[s] - depths_m[m])
         for s in ("s1", "s2")]
        for m in ("m1", "m2")
    ])  # fmt: skip
    excess = np.clip(low_m - ranges, 0.0, None) + np.clip(ranges - high_m, 0.0, None)
    return {"outside": steps * int((excess > 0).sum()), "outside_m": steps * float(excess.sum()),
            "min_range_m": float(ranges.min()), "max_range_m": float(ranges.max())}  # fmt: skip


def test_plan_window_holds_slant_ranges_where_depths_differ(tmp_path: Path) -> None:
    deep = {"s1": 220.0, "s2": 120.0, "m1": 0.0, "m2": 60.0}
    flat = dict.fromkeys(deep, 0.0)
    # (m1, m2) x (s1, s2): horizontal ranges 500, 250, 538.5 and 390.5 m, slant 546.3, 277.3, 561.8 and
    # 395.1 m; of [260, 540], one horizontal range is below (250 m), two slant ranges above (546 and 562 m)
    for depths in (deep, flat):
        scenario = _depth_scenario(tmp_path, **depths)
        expected = _expected_window(depths, 8, 260.0, 540.0)
        window = g.plan_window(scenario, "straight")
        assert window["outside"] == expected["outside"]
        for key in ("outside_m", "min_range_m", "max_range_m"):
            assert window[key] == pytest.approx(expected[key], abs=1e-6), key
    assert _expected_window(deep, 8, 260.0, 540.0)["outside"] == 16  # m1-s1 and m2-s1, each of 8 cycles
    assert _expected_window(flat, 8, 260.0, 540.0)["outside"] == 8  # m1-s2


def test_a_depth_scenarios_key_says_its_window_is_slant(tmp_path: Path) -> None:
    from eval.fleets import FleetRanges, generate_fleet

    deep = _depth_scenario(tmp_path, s1=220.0, s2=120.0, m1=0.0, m2=60.0)
    flat = _depth_scenario(tmp_path, s1=0.0, s2=0.0, m1=0.0, m2=0.0)
    assert g.method_key(deep, "straight", 4)["window_ranges"] == "slant"
    assert "window_ranges" not in g.method_key(flat, "straight", 4)
    fleet = generate_fleet(3, 0, FleetRanges())  # generated fleets are flat: their keys are as before
    assert set(g.method_key(fleet, "fim", 10)) == {"scenario", "method", "seeds"}


def test_plan_window_follows_a_yoyo_slave_cycle_by_cycle(tmp_path: Path) -> None:
    from eval.scenario import with_overrides

    yoyo = {"kind": "yoyo", "amplitude_m": 40.0, "period_s": 80.0}  # 2 m/s down first, turning every 20 s
    scenario = with_overrides(
        _depth_scenario(tmp_path, s1=220.0, s2=120.0, m1=0.0, m2=60.0),
        [("mission.steps", 6), ("slaves.1.depth_profile", yoyo), ("cost.r_min_m", 265.0)],
    )
    s2_m = [140.0, 160.0, 140.0, 120.0, 100.0, 80.0]  # at the ends of cycles 1..6 (t = 10 .. 60 s)
    m1_s2 = [np.hypot(250.0, d) for d in s2_m]
    m2_s2 = [np.hypot(np.hypot(300.0, 250.0), d - 60.0) for d in s2_m]
    s1 = [np.hypot(500.0, 220.0), np.hypot(np.hypot(200.0, 500.0), 160.0)]  # m1, m2 to s1: 546.3, 561.8 m
    ranges = np.array([*m1_s2, *m2_s2, *(6 * s1)])
    window = g.plan_window(scenario, "straight")
    # the last cycle alone takes s2 within 265 m of m1 (hypot(250, 80) = 262.5 m), s1 is beyond 540 m all along
    assert window["outside"] == 1 + 12
    assert window["min_range_m"] == pytest.approx(np.hypot(250.0, 80.0)) and window["max_range_m"] == pytest.approx(s1[1])
    expected_m = (265.0 - np.hypot(250.0, 80.0)) + 6 * sum(r - 540.0 for r in s1)
    assert window["outside_m"] == pytest.approx(expected_m) and ranges.min() == pytest.approx(window["min_range_m"])


def test_ctrl_c_keeps_the_measured_fleets_and_a_rerun_reads_them_back(tmp_path: Path) -> None:
    import re

    from tests.test_interrupt import interrupt_after_first_seed

    out = tmp_path / "gen"
    tiny = ["--generator-seed", "1", "--seeds", "2", "--methods", "dr,straight", "--set", "mission.steps=10"]
    status, err = interrupt_after_first_seed("generalise", *tiny, "--count", "40", "--jobs", "2", "--out", str(out))
    assert status == 130 and "Traceback" not in err and "KeyboardInterrupt" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("cenav")]
    found = re.fullmatch(rf"cenav: (\d+) fleets? measured, kept in {re.escape(str(out))} \(the same command resumes\)", lines[0])
    assert found is not None and lines[1:] == ["cenav: interrupted"], lines
    kept = int(found.group(1))
    assert 1 <= kept < 40
    measured = sorted(p.parent.name for p in (out / "fleets").glob("*/*.json"))
    assert measured == sorted(2 * [f"fleet-1-{i:03d}" for i in range(kept)])  # the fleet it stopped in: nothing
    again = run_cli("generalise", *tiny, "--count", str(kept), "--no-progress", "--executor", "dask://127.0.0.1:9",
                    "--out", str(out))  # fmt: skip
    assert again.returncode == 0 and f"/{kept} fleets" in again.stdout, again.stderr  # read back: no pool opened


def test_one_pool_serves_every_fleet_and_a_run_with_all_cached_opens_none(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from collections.abc import Iterator
    from contextlib import contextmanager

    from eval.executor import ExecutorSpec, TaskPool

    opened: list[tuple[ExecutorSpec, int | None, int | None]] = []
    used: list[TaskPool] = []
    real_open_pool = g.open_pool

    @contextmanager
    def counted(spec: ExecutorSpec, jobs: int | None = None, tasks: int | None = None) -> Iterator[TaskPool]:
        opened.append((spec, jobs, tasks))
        with real_open_pool(spec, jobs, tasks) as pool:
            yield pool

    def fake(scenario: Any, methods: Any, bench: g.Benchmark, out: Path, pool: TaskPool) -> tuple[dict[str, Any], None]:
        used.append(pool)
        return {m: {"fleet_mean_m": [1.0, 2.0], "worst_slave_m": [1.0, 2.0], "lost_tracks": 0, "window": None}
                for m in methods}, None  # fmt: skip

    monkeypatch.setattr(g, "open_pool", counted)
    monkeypatch.setattr(g, "measure_methods", fake)
    bench = g.Benchmark(4, 3, 6, BENCH.methods, BENCH.baselines, jobs=1)
    g.run_benchmark(bench, tmp_path, progress=False)
    assert len(opened) == 1 and opened[0][1:] == (1, 6) and len(used) == 3 and all(p is used[0] for p in used)
    g.run_benchmark(bench, tmp_path, progress=False, executor=ExecutorSpec("dask", "tcp://127.0.0.1:9"))
    assert len(opened) == 1 and len(used) == 3  # every fleet read back: no pool, no scheduler asked
