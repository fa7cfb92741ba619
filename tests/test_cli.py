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


# --- the small things a user meets first ------------------------------------------------------------------


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from eval.cli import main, version

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"cenav {version()}"
    assert version() != ""


def _error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    from eval.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


def test_near_miss_names_get_a_suggestion(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[mision]\nsteps = 3\n', encoding="utf-8")
    assert "did you mean 'mission'?" in _error(["scenario", "check", str(bad)], capsys)
    bad.write_text('name = "x"\n[mission]\nstepz = 3\n', encoding="utf-8")
    assert "mission: Object contains unknown field `stepz`; did you mean 'steps'?" in _error(
        ["scenario", "check", str(bad)], capsys
    )
    out = str(tmp_path / "o")
    sweep = _error(["sweep", "paper", "--set", "slaves.0.sped=1,2", "--out", out], capsys)
    assert "--set slaves.0.sped: no such config key; did you mean 'speed'?" in sweep
    err = _error(["eval", "paper", "--methods", "zigzg", "--out", out], capsys)
    assert "did you mean 'zigzag'?" in err
    assert "known: ce, ce-sampled, dr, fim, random, straight, zigzag" in err  # dr and ce-sampled listed too
    assert "did you mean" not in _error(["eval", "paper", "--methods", "qqqqqq", "--out", out], capsys)


def test_a_bad_leaderboard_entry_names_the_entry_not_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["leaderboard", "--scenarios", "paper", "--methods", "fim@planner.fim.horizn=3", "--out", str(tmp_path)]
    err = _error(argv, capsys)
    assert "--methods fim@planner.fim.horizn=3: planner.fim.horizn: no such config key; did you mean 'horizon'?" in err
    assert "--set" not in err
    argv[4] = "fim@planner.fim.horizon=0"
    err = _error(argv, capsys)
    assert "--methods fim@planner.fim.horizon=0: planner.fim.horizon" in err and "--set" not in err
    argv[4] = "fim@planner.horizon=3"  # a fim option outside [planner.fim]: the message says where it goes
    err = _error(argv, capsys)
    assert "planner.horizon: no such config key; an option of fim: planner.fim.horizon" in err


def test_train_into_a_checkpoint_without_resume_is_refused(small_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "trained"
    out.mkdir()
    (out / "policy.pt").write_bytes(b"a checkpoint")
    err = _error(["train", str(small_file), "--out", str(out), "--max-iterations", "1", "--no-progress"], capsys)
    assert "holds a training checkpoint" in err and "--resume" in err
    assert (out / "policy.pt").read_bytes() == b"a checkpoint"  # untouched


def test_a_policy_of_another_geometry_is_refused_unless_forced(small_file: Path, tmp_path: Path) -> None:
    from eval.scenario import to_toml, with_override

    out = tmp_path / "trained"
    train = run_cli("train", str(small_file), "--out", str(out), "--max-iterations", "2", "--no-progress")
    assert train.returncode == 0, train.stderr
    moved = tmp_path / "moved.toml"  # the same fleet and actions, another start: the policy still loads
    moved.write_text(to_toml(with_override(load_scenario(small_file), "slaves.0.start", [400.0, -300.0])))
    common = ["--methods", "ce", "--seeds", "1", "--jobs", "1", "--no-progress", "--policy", str(out / "policy.pt")]
    same = run_cli("eval", str(small_file), *common, "--out", str(tmp_path / "same"))
    other = run_cli("eval", str(moved), *common, "--out", str(tmp_path / "other"))
    assert same.returncode == 0 and "warning" not in same.stderr, same.stderr
    assert other.returncode == 2 and len(other.stderr.strip().splitlines()) == 1, other.stderr
    assert f"cenav: error: --policy {out / 'policy.npz'}: trained on another geometry (scenario 'small'" in other.stderr
    forced = run_cli("eval", str(moved), *common, "--force", "--out", str(tmp_path / "forced"))
    assert forced.returncode == 0, forced.stderr
    assert f"cenav: warning: --policy {out / 'policy.npz'}: trained on another geometry (scenario 'small'" in forced.stderr


def test_cenav_channel_by_hand_says_what_the_mission_did(small_file: Path, tmp_path: Path) -> None:
    from types import SimpleNamespace

    from eval.commands.channel import _summary
    from eval.metrics import run_metrics

    scenario = load_scenario(small_file)
    result = run_inproc(scenario, make_method("zigzag", scenario), 9)
    spec = SimpleNamespace(method="zigzag", filter_kind="ekf")
    text = _summary(result, scenario, spec, 9, tmp_path)
    lines = text.splitlines()
    assert lines[0] == f"small: method zigzag, seed 9, 12 cycles of 10 s, {len(result.deliveries)} pings"
    expected = run_metrics(result.records, scenario, uses_ranges=True)
    assert lines[1] == f"  s1: avg error {expected['s1']['avg_error_m']:.1f} m, max {expected['s1']['max_error_m']:.1f} m, rms {expected['s1']['rms_error_m']:.1f} m"
    assert lines[-1].startswith(f"wrote {tmp_path}/trace.csv")
