"""``cenav eval`` and ``cenav run`` end to end, as a user runs them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from eval.methods import make_method
from eval.mission import run_inproc
from eval.scenario import load_scenario
from eval.trace_io import read_trace
from tests.conftest import run_cli


def test_eval_writes_metrics_in_the_spec_schema(small_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "eval"
    result = run_cli(
        "eval",
        str(small_file),
        "--methods",
        "dr,straight,random",
        "--seeds",
        "3",
        "--jobs",
        "2",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == "small" and metrics["seeds"] == [3, 4, 5]
    assert set(metrics["methods"]) == {"dr", "straight", "random"}
    for method in metrics["methods"].values():
        assert set(method["slaves"]) == {"s1", "s2"}
        for entry in method["slaves"].values():
            for key in ("avg_error_m", "max_error_m", "rms_error_m", "pcrlb_m"):
                assert np.isfinite(entry[key]) and entry[key] >= 0.0
    assert "| random | s2 |" in (out / "metrics.md").read_text()


def test_eval_is_the_same_serial_and_parallel(small_file: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    for out, jobs in ((a, "1"), (b, "2")):
        assert (
            run_cli(
                "eval",
                str(small_file),
                "--methods",
                "random",
                "--seeds",
                "2",
                "--jobs",
                jobs,
                "--no-progress",
                "--out",
                str(out),
            ).returncode
            == 0
        )
    assert json.loads((a / "metrics.json").read_text()) == json.loads((b / "metrics.json").read_text())


def test_run_writes_a_trace_numpy_loads(small_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = run_cli("run", str(small_file), "--method", "zigzag", "--seed", "9", "--out", str(out))
    assert result.returncode == 0, result.stderr
    for name in ("trace.csv", "deliveries.csv", "metrics.json", "trajectories.png"):
        assert (out / name).stat().st_size > 0
    table = np.genfromtxt(out / "trace.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert len(table) == 4 * 13 and {"true_x_m", "nav_x_m", "dr_y_m"} <= set(table.dtype.names)
    scenario = load_scenario(small_file)
    expected = run_inproc(scenario, make_method("zigzag", scenario), 9).records
    assert read_trace(out / "trace.csv") == expected
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["seeds"] == [9] and set(metrics["methods"]["zigzag"]["slaves"]) == {"s1", "s2"}
