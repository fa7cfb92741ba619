"""``cenav eval`` and ``cenav run`` end to end, as a user runs them."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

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
    assert len(table) == 4 * 13 and {"true_x_m", "nav_x_m", "dr_y_m"} <= set(table.dtype.names or ())
    scenario = load_scenario(small_file)
    expected = run_inproc(scenario, make_method("zigzag", scenario), 9).records
    assert read_trace(out / "trace.csv") == expected
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["seeds"] == [9] and set(metrics["methods"]["zigzag"]["slaves"]) == {"s1", "s2"}


# --- a full disk -----------------------------------------------------------------------------------------


@pytest.fixture
def full_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1 MiB tmpfs filled to its last 8 KiB (skipped where tmpfs cannot be mounted)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)], capture_output=True, check=False)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        with (disk / "filler").open("wb") as fh:
            fh.write(b"\0" * (1024 * 1024 - 8192))
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def _one_failed_line(result: subprocess.CompletedProcess[str]) -> None:
    assert result.returncode == 1, result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "No space left on device" in lines[0] and "Traceback" not in result.stderr, lines


def test_a_full_disk_fails_run_with_one_line_and_no_partial_file(full_disk: Path, small_file: Path) -> None:
    out = full_disk / "run"
    _one_failed_line(run_cli("run", str(small_file), "--out", str(out)))
    finals = {"trace.csv": "agent,role,cycle", "deliveries.csv": "sender,receiver", "metrics.json": "{"}
    written = {p.name for p in out.iterdir()}
    assert written <= set(finals), written  # no temporary file left behind
    for name in written:  # what is there is whole: the last line is complete
        text = (out / name).read_text()
        assert text.startswith(finals[name]) and text.endswith("\n"), name
    assert len(written) < len(finals)  # and the disk did run out


def test_a_full_disk_fails_train_and_eval_with_one_line(full_disk: Path, small_file: Path) -> None:
    _one_failed_line(run_cli("train", str(small_file), "--max-iterations", "2", "--no-progress", "--out",
                             str(full_disk / "train")))  # fmt: skip
    for name in ("policy.pt", "policy.npz"):  # written atomically: absent, never truncated
        assert not (full_disk / "train" / name).exists()
    _one_failed_line(run_cli("eval", str(small_file), "--methods", "random", "--seeds", "2", "--no-progress", "--out",
                             str(full_disk / "eval")))  # fmt: skip
    for path in (full_disk / "eval").iterdir():  # eval's writers are atomic: no temporary or empty file left
        assert not path.name.endswith(".tmp") and path.stat().st_size > 0, path
