"""The torch engine on a CUDA GPU against the torch engine on the CPU (skipped where torch sees no GPU).

Both trainers draw their uniforms from one seeded CPU generator, so they sample the same actions as long
as their trajectories agree: the engines differ only in cos/sin's last bit, and after three CE
iterations the elite costs, the elite threshold η and the visited states must still agree.
"""

from __future__ import annotations

import math

import pytest
import torch

if not torch.cuda.is_available():
    pytest.skip("torch sees no CUDA device", allow_module_level=True)

from eval.scenario import load_scenario, with_override
from training.ce import CETrainer
from training.job import training_job
from training.policy import TabularPolicy

ITERATIONS = 3


class SharedDraws(CETrainer):
    """A trainer whose uniforms come from a seeded CPU generator, whatever its device."""

    shared: torch.Generator

    def draw_uniforms(self, out: torch.Tensor | None = None) -> torch.Tensor:
        """The next (N, B, L, M) uniforms of the CPU generator ``self.shared``, on this trainer's device."""
        shape = (self.problem.steps, self.runs, self.cfg.samples, self.problem.masters)
        u = torch.rand(shape, generator=self.shared, dtype=torch.float64).to(self.device)
        if out is None:
            return u
        out.copy_(u)
        return out


def trained(device: str) -> SharedDraws:
    """Two runs of the paper scenario (100 samples each) after ``ITERATIONS`` CE iterations on ``device``."""
    scenario = with_override(load_scenario("paper"), "training.samples", 100)
    job = training_job(scenario, [0, 1], device=device, engine="torch")
    trainer = SharedDraws(job.problem, job.spec, job.cost, job.training, job.seeds, job.engine)
    trainer.shared = torch.Generator().manual_seed(7)
    for _ in range(ITERATIONS):
        trainer.step()
    return trainer


def test_torch_engine_on_cuda_trains_as_on_the_cpu() -> None:
    gpu, cpu = trained("cuda"), trained("cpu")
    assert gpu.device.type == "cuda" and gpu.engine.describe().startswith("torch on cuda")
    for run in range(2):
        assert len(gpu.history[run]) == ITERATIONS
        for g, c in zip(gpu.history[run], cpu.history[run], strict=True):
            assert math.isfinite(g["eta"]) and g["eta"] > 0.0
            for key in ("eta", "elite_angle_cost", "elite_distance_cost", "best_cost"):
                assert g[key] == pytest.approx(c[key], rel=1e-9, abs=1e-9), key
    assert isinstance(gpu.policy, TabularPolicy) and isinstance(cpu.policy, TabularPolicy)
    assert torch.equal(gpu.policy.index.counts.cpu(), cpu.policy.index.counts)
    assert int(cpu.policy.index.counts.min()) > 0
