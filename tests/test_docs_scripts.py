"""Every study script under ``docs/`` runs, on a tiny case of the study it documents.

The scripts are measurements, not product commands, but the docs quote what they print: a script that no
longer runs against the product would go unseen.  Each runs in a fresh interpreter, as the docs show.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eval.scenario import load_scenario, to_toml, with_overrides
from tests.conftest import REPO, run_cli

pytestmark = pytest.mark.slow

STUDY = REPO / "docs" / "closed_loop" / "study.toml"
SCRIPTS = sorted(p.relative_to(REPO).as_posix() for p in (REPO / "docs").rglob("*.py"))


def test_the_scripts_tested_here_are_every_script_under_docs() -> None:
    assert SCRIPTS == [
        "docs/closed_loop/ablation.py",
        "docs/closed_loop/analyse.py",
        "docs/closed_loop/departure.py",
        "docs/closed_loop/paired.py",
        "docs/ocean/clock_study.py",
        "docs/ocean/mismatch.py",
    ]


def _script(*args: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, cwd=REPO, timeout=900, check=False
    )
    assert proc.returncode == 0, proc.stderr
    return proc


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The closed-loop study, 4 cycles long."""
    path = tmp_path_factory.mktemp("study") / "tiny.toml"
    path.write_text(to_toml(with_overrides(load_scenario(STUDY), [("mission.steps", 4)])), encoding="utf-8")
    return path


def test_ablation_prints_every_variant(tiny: Path) -> None:
    out = _script("docs/closed_loop/ablation.py", str(tiny), "2", "-0.2").stdout
    rows = [line.split(" | ")[0].lstrip("| ") for line in out.splitlines()[2:]]
    assert rows == [
        "open",
        "guarded",
        "guarded, tree only",
        "unguarded",
        "no ping credit",
        "planned slaves",
        "open, trace²",
        "unguarded, trace²",
    ]


def test_departure_prints_every_current_and_method(tiny: Path) -> None:
    out = _script("docs/closed_loop/departure.py", str(tiny), "1").stdout
    assert len(out.splitlines()) == 2 + 3 * 3


def test_paired_compares_closed_loop_fim_with_every_open_loop_method(tiny: Path, tmp_path: Path) -> None:
    closed = tmp_path / "closed.toml"
    closed.write_text(
        to_toml(with_overrides(load_scenario(tiny), [("planner.state_from", "reports")])), encoding="utf-8"
    )
    for scenario, methods, out in ((tiny, "fim,straight", "open"), (closed, "fim", "closed")):
        proc = run_cli(
            "eval", str(scenario), "--methods", methods, "--seeds", "2", "--out", str(tmp_path / out)
        )
        assert proc.returncode == 0, proc.stderr
    out = _script(
        "docs/closed_loop/paired.py",
        str(tmp_path / "open/metrics.json"),
        str(tmp_path / "closed/metrics.json"),
    )
    assert "straight" in out.stdout and "slave3" in out.stdout


def test_clock_study_prints_every_case_and_filter_and_draws_the_figure(tmp_path: Path) -> None:
    tiny = tmp_path / "clocks.toml"
    study = load_scenario(REPO / "docs" / "ocean" / "clock_study.toml")
    tiny.write_text(to_toml(with_overrides(study, [("mission.steps", 4)])), encoding="utf-8")
    figure = tmp_path / "clocks.png"
    out = _script(
        "docs/ocean/clock_study.py",
        "1",
        str(tiny),
        "--drifts",
        "0,5",
        "--method",
        "straight",
        "--figure",
        str(figure),
    ).stdout
    rows = [line for line in out.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert [row.split(" | ")[2] for row in rows] == [
        "none",
        "offset",
        "offset-drift",
    ] * 4  # 2 offsets x 2 drifts
    assert figure.stat().st_size > 0


def _policy(path: Path) -> Path:
    """A CE policy of random weights for the study's fleet (2 masters, 3 slaves, 4 cycles)."""
    from agents.planning.policy import FactoredPolicy, feature_offsets, state_spec, write_policy_npz

    scenario = load_scenario(STUDY)
    spec = state_spec(scenario.mdp, 2, 3, 4)
    actions = np.asarray(scenario.mdp.actions_rps)
    weights = np.random.default_rng(1).normal(0.0, 1.0, (sum(spec.radices), 2, len(actions)))
    write_policy_npz(
        FactoredPolicy(spec, actions, feature_offsets(spec), weights, np.zeros((2, len(actions)))), path
    )
    return path


def test_analyse_writes_the_tables_and_figures_of_four_sweeps(tiny: Path, tmp_path: Path) -> None:
    policy = _policy(tmp_path / "policy.npz")
    sweeps = tmp_path / "sw"
    current, loss = "environment.current.east_mps=0,-0.2", "channel.loss.report_probability=0,0.4"
    closed = ("--set", "planner.state_from=reports")
    runs = {
        "current-open": ("--set", current, "--methods", "fim,ce,straight"),
        "current-closed": ("--set", current, *closed, "--methods", "fim,ce"),
        "loss-open": (
            "--set",
            loss,
            "--set",
            "environment.current.east_mps=-0.2",
            "--methods",
            "fim,ce,straight",
        ),
        "loss-closed": (
            "--set",
            loss,
            "--set",
            "environment.current.east_mps=-0.2",
            *closed,
            "--methods",
            "fim,ce",
        ),
    }
    for name, args in runs.items():
        proc = run_cli(
            "sweep",
            str(tiny),
            *args,
            "--policy",
            str(policy),
            "--seeds",
            "2",
            "--jobs",
            "1",
            "--out",
            str(sweeps / name),
        )
        assert proc.returncode == 0, proc.stderr
    out = tmp_path / "analysis"
    _script("docs/closed_loop/analyse.py", str(sweeps), str(out))
    tables = (out / "tables.md").read_text(encoding="utf-8")
    assert tables.count("| slave1 |") == 4 and (out / "current.png").stat().st_size > 0
    assert (out / "loss.png").stat().st_size > 0


def test_mismatch_compares_every_assumed_speed_with_the_matched_filter(tmp_path: Path) -> None:
    out = tmp_path / "mismatch"
    args = ("--seeds", "3", "--steps", "6", "--speeds", "1480,1500")
    printed = _script("docs/ocean/mismatch.py", str(out), *args).stdout
    rows = [line.split(" | ")[0].lstrip("| ") for line in printed.splitlines() if line.startswith("| ")]
    errors = ["assumed c (m/s)", "---", "true profile (matched)", "1480", "1500"]
    assert rows == [*errors, "assumed c (m/s)", "---", "1480", "1500"]  # then the range biases
    study = json.loads((out / "mismatch.json").read_text(encoding="utf-8"))
    matched, low = study["rows"][0], study["rows"][1]
    assert matched["assumed_mps"] == 0.0 and matched["slaves"]["slave1"]["minus_matched_m"] == 0.0
    assert study["seeds"] == [0, 1, 2] and study["steps"] == 6
    # the paired difference is the difference of the means, on the same seeds
    for slave in ("slave1", "slave2", "slave3", "mean"):
        a, b = low["slaves"][slave]["mean_m"], matched["slaves"][slave]["mean_m"]
        assert low["slaves"][slave]["minus_matched_m"] == pytest.approx(a - b, abs=1e-9)
    # a 1 km range at 1480 m/s: every ray's mean above 400 m lies within the profile's 1489..1517 m/s there
    lowest, highest = (1480.0 / 1517.0 - 1.0) * 1000.0, (1480.0 / 1489.0 - 1.0) * 1000.0
    assert all(lowest < v < highest for v in low["range_bias_m"].values())
    assert (out / "mismatch.png").stat().st_size > 10_000 and (out / "mismatch.md").read_text() in printed
