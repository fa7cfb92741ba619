"""Depth in the figures: a depth-versus-time panel under the track figures where the vehicles' depths
differ (the flat world keeps its panels), and the sound-speed profile, true and assumed, in the reports of
``cenav run`` and ``cenav eval`` where the water has one."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np
import pytest

from eval.figures import FigureData, _tracks
from eval.methods import make_method
from eval.mission import run_inproc
from eval.ocean_plots import plot_sound_speed
from eval.ocean_summary import depth_series, has_profile, sound_speed_markdown
from eval.plots import plot_trajectories
from eval.scenario import Scenario, load_scenario, to_toml, with_overrides
from tests.conftest import run_cli

YOYO = {"kind": "yoyo", "amplitude_m": 100.0, "period_s": 200.0}


def _short(name: str, *more: tuple[str, Any]) -> Scenario:
    return with_overrides(load_scenario(name), [("mission.steps", 6), *more])


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[plt.Figure]]:
    """Every figure the code under test closes, kept open for the test to inspect."""
    kept: list[plt.Figure] = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    yield kept
    for fig in kept:
        close(fig)


def _triangle_m(mean_m: float, amplitude_m: float, period_s: float, t_s: float) -> float:
    """The yo-yo from its definition: down first at 4A / T from the mean, turning at ±A."""
    phase = (t_s / period_s) % 1.0
    if phase < 0.25:
        return mean_m + 4.0 * amplitude_m * phase
    if phase < 0.75:
        return mean_m + amplitude_m - 4.0 * amplitude_m * (phase - 0.25)
    return mean_m - amplitude_m + 4.0 * amplitude_m * (phase - 0.75)


def test_depth_series_holds_the_masters_and_swims_the_yoyo() -> None:
    scenario = _short("thermocline", ("slaves.1.depth_profile", YOYO), ("masters.1.depth_m", 50.0))
    series = depth_series(scenario)
    assert series.times_s[0] == 0.0 and series.times_s[-1] == 60.0
    assert np.all(series.depths_m["master1"] == 0.0) and np.all(series.depths_m["master2"] == 50.0)
    assert np.all(series.depths_m["slave3"] == 400.0)
    expected = [_triangle_m(300.0, 100.0, 200.0, t) for t in series.times_s]
    np.testing.assert_allclose(series.depths_m["slave2"], expected, atol=1e-9)
    assert series.differ and not depth_series(_short("paper")).differ


def test_one_depth_for_every_vehicle_is_flat() -> None:
    level = [(f"slaves.{i}.depth_m", 120.0) for i in range(3)]
    level += [(f"masters.{i}.depth_m", 120.0) for i in range(2)]
    assert not depth_series(_short("paper", *level)).differ


def _png_shape(path: Path) -> tuple[int, int]:
    height, width = matplotlib.image.imread(str(path)).shape[:2]
    return height, width


def _trajectories(scenario: Scenario, path: Path) -> None:
    records = run_inproc(scenario, make_method("zigzag", scenario), 2).records
    masters, slaves = [m.name for m in scenario.masters], [s.name for s in scenario.slaves]
    plot_trajectories(records, masters, slaves, "t", path, depth_series(scenario))


def test_flat_trajectories_keep_one_panel(tmp_path: Path, figures: list[plt.Figure]) -> None:
    _trajectories(_short("paper"), tmp_path / "flat.png")
    assert [len(fig.axes) for fig in figures] == [1]
    assert _png_shape(tmp_path / "flat.png") == (770, 880)  # 8 x 7 in at 110 dpi, as before depths


def test_trajectories_gain_a_depth_panel_where_depths_differ(
    tmp_path: Path, figures: list[plt.Figure]
) -> None:
    scenario = _short("thermocline", ("slaves.1.depth_profile", YOYO))
    _trajectories(scenario, tmp_path / "deep.png")
    (fig,) = figures
    plan, depth = fig.axes
    assert plan.get_xlabel() == "x east (m)" and depth.get_xlabel() == "time (s)"
    bottom, top = depth.get_ylim()
    assert bottom > 400.0 and top < 0.0  # depth grows downwards
    lines = {line.get_label(): line for line in depth.get_lines()}
    assert set(lines) == {"slave1", "slave2", "slave3", "master1", "master2"}
    np.testing.assert_array_equal(lines["slave3"].get_ydata(), 400.0)
    assert max(lines["slave2"].get_ydata()) == 400.0  # at t = T / 4 = 50 s, the yo-yo's deepest
    # each slave's depth in the colour of its track
    track_colors = {line.get_label(): line.get_color() for line in plan.get_lines()}
    assert all(lines[s].get_color() == track_colors[f"{s} true"] for s in ("slave1", "slave2", "slave3"))
    height, width = _png_shape(tmp_path / "deep.png")
    assert width == 880 and height > 770


def test_the_reproduction_track_figures_gain_the_panel_too(tmp_path: Path, figures: list[plt.Figure]) -> None:
    deep, flat = _short("thermocline"), _short("paper")
    for scenario, name in ((deep, "deep.png"), (flat, "flat.png")):
        records = run_inproc(scenario, make_method("zigzag", scenario), 2).records
        data = FigureData(
            histories={}, chosen_seed=0, problem=None, spec=None, trace=None,  # type: ignore[arg-type]
            records=records, record_seed=2, errors_m={},
            slave_names=[s.name for s in scenario.slaves], master_names=[m.name for m in scenario.masters],
            depths=depth_series(scenario),
        )  # fmt: skip
        _tracks(data, "nav_m", "Fig. 13", tmp_path / name)
    assert [len(fig.axes) for fig in figures] == [2, 1]


def _mean_speed_mps(speed_at: Any, top_m: float, bottom_m: float) -> float:
    """The harmonic mean over [top, bottom] by quadrature (Simpson's rule on a fine grid)."""
    z = np.linspace(top_m, bottom_m, 20_001)
    slowness = 1.0 / np.array([speed_at(float(d)) for d in z])
    h = z[1] - z[0]
    integral = (
        h / 3.0 * (slowness[0] + slowness[-1] + 4 * slowness[1:-1:2].sum() + 2 * slowness[2:-1:2].sum())
    )
    return (bottom_m - top_m) / integral


def _mackenzie_mps(t: float, s: float, d: float) -> float:
    """Mackenzie (1981), written out again from the paper."""
    return (1448.96 + 4.591 * t - 5.304e-2 * t**2 + 2.374e-4 * t**3 + 1.340 * (s - 35) + 1.630e-2 * d
            + 1.675e-7 * d**2 - 1.025e-2 * t * (s - 35) - 7.139e-13 * t * d**3)  # fmt: skip


def test_the_profile_figure_draws_the_true_and_the_assumed_speed(
    tmp_path: Path, figures: list[plt.Figure]
) -> None:
    thermocline = load_scenario("thermocline")
    table = thermocline.environment.sound_speed
    constant = with_overrides(thermocline, [("filter.assumed_sound_speed_mps", 1490.0)])
    own = {"kind": "profile", "depths_m": [0.0, 500.0], "speeds_mps": [1510.0, 1490.0]}
    profile = with_overrides(thermocline, [("filter.assumed_sound_speed", own)])
    for i, scenario in enumerate((thermocline, constant, profile)):
        plot_sound_speed(scenario, tmp_path / f"{i}.png")
        assert _png_shape(tmp_path / f"{i}.png") == (660, 715)
    axes = [fig.axes[0] for fig in figures]
    lines = [{line.get_label(): line for line in ax.get_lines()} for ax in axes]
    knots = lines[0]["table depths"]
    expected = [
        _mackenzie_mps(t, s, d)
        for t, s, d in zip(table.temperatures_c, table.salinities_psu, table.depths_m, strict=True)
    ]
    deep_enough = [d for d in table.depths_m if d <= 500.0]  # the figure reaches 1.25 x the deepest slave
    np.testing.assert_allclose(knots.get_ydata(), deep_enough)
    np.testing.assert_allclose(knots.get_xdata(), expected[: len(deep_enough)], rtol=1e-12)
    assert axes[0].get_ylim() == (500.0, 0.0)
    assert "assumed: the true profile" in lines[0]
    np.testing.assert_array_equal(
        lines[1]["assumed: one speed, 1490 m/s, at every depth"].get_xdata(), 1490.0
    )
    assumed = lines[2]["assumed: a profile of their own"]
    np.testing.assert_allclose(assumed.get_xdata(), 1510.0 - 20.0 * np.asarray(assumed.get_ydata()) / 500.0)


def test_the_report_section_gives_the_ray_mean_speeds() -> None:
    scenario = with_overrides(load_scenario("thermocline"), [("filter.assumed_sound_speed_mps", 1500.0)])
    from eval.ocean_summary import true_profile

    water = true_profile(scenario)
    text = sound_speed_markdown(scenario)
    assert (
        "one speed, 1500 m/s, at every depth" in text
        and "![sound speed against depth](sound_speed.png)" in text
    )
    for name, depth_m in (("slave1", 200.0), ("slave3", 400.0)):
        c_bar = _mean_speed_mps(water.speed_at_mps, 0.0, depth_m)
        assert f"| {name} | {depth_m:g} | master1 | {c_bar:.1f} | 1500.0 |" in text
    assert sound_speed_markdown(load_scenario("paper")) == ""
    assert has_profile(with_overrides(load_scenario("paper"), [("filter.assumed_sound_speed", {
        "kind": "profile", "depths_m": [0.0], "speeds_mps": [1490.0]})]))  # fmt: skip


@pytest.mark.slow
def test_cenav_run_and_eval_draw_the_profile_only_where_there_is_one(tmp_path: Path) -> None:
    for name in ("thermocline", "paper"):
        path = tmp_path / f"{name}.toml"
        path.write_text(to_toml(_short(name)), encoding="utf-8")
        run = run_cli("run", str(path), "--method", "zigzag", "--out", str(tmp_path / f"run-{name}"))
        assert run.returncode == 0, run.stderr
        ev = run_cli("eval", str(path), "--methods", "dr,zigzag", "--seeds", "2", "--jobs", "1",
                     "--no-progress", "--out", str(tmp_path / f"eval-{name}"))  # fmt: skip
        assert ev.returncode == 0, ev.stderr
        deep = name == "thermocline"
        assert (tmp_path / f"run-{name}" / "sound_speed.png").exists() == deep
        assert ("sound_speed.png" in run.stdout) == deep
        assert (tmp_path / f"eval-{name}" / "sound_speed.png").exists() == deep
        report = (tmp_path / f"eval-{name}" / "metrics.md").read_text(encoding="utf-8")
        assert ("## Sound speed" in report) == deep
        height, _ = _png_shape(tmp_path / f"run-{name}" / "trajectories.png")
        assert (height > 770) == deep
