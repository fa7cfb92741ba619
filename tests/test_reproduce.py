"""``cenav reproduce`` end to end (few seeds and iterations), its files and its bad input."""

from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path

import msgspec
import numpy as np
import pytest

from agents.planning.policy import PolicyTable, load_policy
from eval.reproduce_report import PAPER_TABLE3
from eval.scenario import Scenario
from eval.training_runs import VARIANTS, apply_variant, choose_run
from tests.conftest import run_cli

FIGURES = (
    "fig06_angle_cost.png", "fig07_distance_cost.png", "fig08_trajectories.png", "fig09_distances.png",
    "fig10_angles.png", "fig11_action_probabilities.png", "fig12_dr_tracks.png", "fig13_cooperative_tracks.png",
    "fig14_errors.png",
)  # fmt: skip


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduction")
    result = run_cli(
        "reproduce", "--out", str(out), "--seeds", "2", "--train-seeds", "2", "--max-iterations", "4",
        "--jobs", "1", "--no-progress",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "slave3" in result.stdout and "done in" in result.stdout
    return out


def test_metrics_follow_the_spec_schema(reproduction: Path) -> None:
    metrics = json.loads((reproduction / "metrics.json").read_text())
    assert metrics["scenario"] == "paper" and metrics["seeds"] == [0, 1]
    assert set(metrics["methods"]) == {"dr", "ce", "straight", "zigzag", "random", "ce_table2"}
    for method in metrics["methods"].values():
        assert set(method["slaves"]) == {"slave1", "slave2", "slave3"}
        for entry in method["slaves"].values():
            for key in ("avg_error_m", "max_error_m", "rms_error_m", "pcrlb_m"):
                assert np.isfinite(entry[key]) and entry[key] >= 0.0
    rep = metrics["reproduce"]
    assert rep["variant"]["name"] == "phase-window" and rep["greedy_plan_check"] is True
    assert len(rep["training"]["runs"]) == 2 and rep["reference_table2"] is not None
    assert rep["peak_memory_mib"]["this_process"] > 0 and rep["total_seconds"] > 0


def test_table3_sets_the_paper_beside_ours(reproduction: Path) -> None:
    table = (reproduction / "table3.md").read_text()
    for slave, values in PAPER_TABLE3.items():
        row = next(line for line in table.splitlines() if line.startswith(f"| {slave} |"))
        for v in values:
            assert f"{v:.1f}" in row or f"{v:.2f}" in row
        assert len(re.findall(r"\d+\.\d ± \d+\.\d", row)) == 4


def test_figures_exist_and_the_report_embeds_them(reproduction: Path) -> None:
    report = (reproduction / "report.md").read_text()
    for name in FIGURES:
        path = reproduction / "figures" / name
        assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"](figures/{name})" in report
    for slave in ("slave1", "slave2", "slave3"):
        assert f"- {slave}: average" in report


def test_the_shipped_policy_loads_without_torch_and_evaluates(reproduction: Path, tmp_path: Path) -> None:
    policy = load_policy(reproduction / "policy.pt")
    assert isinstance(policy, PolicyTable) and policy.spec.time_bins == 100
    assert (reproduction / "training" / "seed_0" / "training.csv").is_file()
    result = run_cli("eval", "paper", "--policy", str(reproduction / "policy.pt"), "--methods", "ce", "--seeds", "1",
                     "--jobs", "1", "--out", str(tmp_path), "--no-progress")  # fmt: skip
    assert result.returncode == 0, result.stderr


def test_the_pool_and_the_training_process_at_once_give_the_serial_result(
    reproduction: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    out = tmp_path_factory.mktemp("overlapped")
    result = run_cli(
        "reproduce", "--out", str(out), "--seeds", "2", "--train-seeds", "2", "--max-iterations", "4",
        "--jobs", "2", "--no-progress",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    serial, overlapped = (json.loads((d / "metrics.json").read_text()) for d in (reproduction, out))
    assert overlapped["methods"] == serial["methods"] and overlapped["comparisons"] == serial["comparisons"]
    for name in ("policy.npz", "policy_table2.npz"):
        a, b = load_policy(reproduction / name), load_policy(out / name)
        assert isinstance(a, PolicyTable) and isinstance(b, PolicyTable)
        assert np.array_equal(a.keys, b.keys) and np.array_equal(a.probs, b.probs)
    for name in ("training/seed_1/training.csv", "training_table2/seed_0/training.csv"):
        a_rows, b_rows = ((d / name).read_text().splitlines() for d in (reproduction, out))
        assert [r.rsplit(",", 1)[0] for r in a_rows] == [r.rsplit(",", 1)[0] for r in b_rows]  # all but seconds
    assert (reproduction / "table3.md").read_text() == (out / "table3.md").read_text()
    assert "compile kernels" in overlapped["reproduce"]["stage_seconds"]  # two workers compiled the kernels


def test_the_reproduction_is_small_and_its_trainings_resumable(reproduction: Path) -> None:
    from training.checkpoint import load_checkpoint

    sizes = {p.relative_to(reproduction).as_posix(): p.stat().st_size for p in reproduction.rglob("*") if p.is_file()}
    policies = {k: v for k, v in sizes.items() if k.endswith((".pt", ".npz"))}
    with zipfile.ZipFile(reproduction / "training" / "policy.pt") as archive:
        unpacked = sum(i.file_size for i in archive.infolist())
    assert sizes["training/policy.pt"] < unpacked / 2  # deflated
    assert set(policies) >= {"policy.pt", "policy.npz", "training/policy.pt", "training/seed_0/policy.npz"}
    payload = load_checkpoint(reproduction / "training" / "policy.pt")  # what `cenav train --resume` reads
    assert payload["config"]["seeds"] == [0, 1] and len(payload["trainer"]["history"]) == 2


def test_unknown_variant_is_bad_input(tmp_path: Path) -> None:
    result = run_cli("reproduce", "--out", str(tmp_path), "--variant", "nope")
    assert result.returncode == 2 and "--variant 'nope'" in result.stderr and "Traceback" not in result.stderr


def test_variants_apply_to_the_scenario(paper: Scenario) -> None:
    sc = apply_variant(paper, VARIANTS["phase-window"])
    assert sc.mdp.time_bins == paper.mission.steps and sc.training.elite_window == 12
    assert sc.training.smoothing_start == 0.7 and sc.cost == paper.cost
    table2 = apply_variant(paper, VARIANTS["table2"])  # eq. (27)'s absolute stop band alone
    assert table2.training.stop_relative == 0.0
    assert msgspec.structs.replace(table2, training=paper.training) == paper


def test_choose_run_prefers_feasible_then_converged_then_cheap() -> None:
    runs = [
        {"converged": True, "greedy_distance_cost": 5.0, "greedy_angle_cost": 1.0},
        {"converged": False, "greedy_distance_cost": 0.0, "greedy_angle_cost": 9.0},
        {"converged": True, "greedy_distance_cost": 0.0, "greedy_angle_cost": 7.0},
        {"converged": True, "greedy_distance_cost": 0.0, "greedy_angle_cost": 8.0},
    ]
    assert choose_run(runs) == 2
    assert choose_run(runs[:2]) == 1
