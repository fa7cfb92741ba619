"""A master's belief of every slave: the planned path, corrected by the latest report, grown by odometry.

Slave s has planned positions p_k at the nodes k = 0..N and, over cycle k, the odometry covariance Q_k
linearised at its planned chord p_{k+1} − p_k (``OdometryModel.chord_covariance_m2``, the one the ``fim``
planner predicts with).  The belief keeps one anchor per slave, (r, m_r, P_r): the node r of the newest
report that has arrived, its estimate m_r and covariance P_r (before any report: r = 0, m_0 = p_0,
P_0 = σ₀²·I, the known launch).  At any node k ≥ r the belief is

    μ_k = m_r + (p_k − p_r)                  (the slave steers along its plan from where it reported)
    Σ_k = P_r + Σ_{j=r}^{k−1} Q_j             (grown by the odometry uncertainty since the report)

A report older than the anchor (out of order, or the same node twice) changes nothing.  The belief never
sees the slaves' ranges between reports, so Σ_k is what the master can claim without them (``fim`` adds
the information of the ranges it plans on top of J_k = Σ_k⁻¹).  See ``docs/closed_loop.md``.

``PolicyFromBelief`` is the trained CE policy planning from the belief: its Table 2 state at node k is
computed from the believed positions μ_k and the masters' poses (closed-loop ``ce``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.estimation import information as info
from agents.models.odometry import OdometryModel
from agents.planning.planners import PlanningProblem
from agents.planning.policy import Policy, check_policy_fits, choose_actions, encode_features


@dataclass
class Anchor:
    """The newest report of one slave that arrived (or the launch).

    Attributes:
        cycle: Node r of the estimate.
        mean_m: Its estimate m_r, metres.
        covariance_m2: Its covariance P_r, shape (2, 2), m².
    """

    cycle: int
    mean_m: np.ndarray
    covariance_m2: np.ndarray


class SlaveBelief:
    """What one master believes of every slave (see the module docstring).

    Args:
        names: Slave names, in scenario order.
        planned_nodes_m: Planned positions at the nodes 0..N, shape (S, N+1, 2), metres.
        odometry: The slaves' odometry model (σ_d, σ_ψ).
        initial_std_m: Standard deviation of the known launch position, metres.
    """

    def __init__(
        self,
        names: tuple[str, ...],
        planned_nodes_m: np.ndarray,
        odometry: OdometryModel,
        initial_std_m: float,
    ) -> None:
        self.names = names
        self.planned_m = np.asarray(planned_nodes_m, dtype=float)
        chords = np.diff(self.planned_m, axis=1)  # (S, N, 2)
        q = np.array([[odometry.chord_covariance_m2(c) for c in slave] for slave in chords]).reshape(
            len(names), -1, 2, 2
        )
        zero = np.zeros((len(names), 1, 2, 2))
        self.grown_m2 = np.concatenate([zero, np.cumsum(q, axis=1)], axis=1)  # Σ_{j<k} Q_j, (S, N+1, 2, 2)
        p0 = np.eye(2) * initial_std_m**2
        self.anchors = [Anchor(0, self.planned_m[s, 0].copy(), p0.copy()) for s in range(len(names))]
        self.reports_used = 0

    def report(
        self, name: str, cycle: int, mean_m: tuple[float, float], covariance_m2: tuple[float, ...]
    ) -> bool:
        """Take a report of slave ``name`` at node ``cycle``; return whether it became the anchor."""
        s = self.names.index(name)
        if cycle <= self.anchors[s].cycle or cycle >= self.planned_m.shape[1]:
            return False
        cov = np.asarray(covariance_m2, dtype=float).reshape(2, 2)
        self.anchors[s] = Anchor(cycle, np.asarray(mean_m, dtype=float), 0.5 * (cov + cov.T))
        self.reports_used += 1
        return True

    def offsets_m(self) -> np.ndarray:
        """m_r − p_r of every slave, shape (S, 2): the shift of its believed path from the planned one."""
        return np.array([a.mean_m - self.planned_m[s, a.cycle] for s, a in enumerate(self.anchors)])

    def mean_m(self, cycle: int) -> np.ndarray:
        """μ_k of every slave at node ``cycle`` (k ≥ every anchor's r), shape (S, 2), metres."""
        return self.planned_m[:, cycle] + self.offsets_m()

    def covariance_m2(self, cycle: int) -> np.ndarray:
        """Σ_k of every slave at node ``cycle``, shape (S, 2, 2), m²."""
        return np.array(
            [
                a.covariance_m2 + self.grown_m2[s, cycle] - self.grown_m2[s, a.cycle]
                for s, a in enumerate(self.anchors)
            ]
        )

    def information(self, cycle: int) -> info.Sym2:
        """J_k = Σ_k⁻¹ of every slave, components (S,), m⁻²."""
        return info.inverse(info.sym2(self.covariance_m2(cycle)))


class PolicyFromBelief:
    """A trained policy run from believed slave positions (closed-loop ``ce``).

    At node k the state (Table 2) is computed from the masters' poses and every slave's μ_k = p_k +
    (m_r − p_r) (``SlaveBelief.mean_m``); the joint action is the policy's greedy one, or drawn from it
    with ``rng``.  The information J_k plays no part (the policy's state has none).

    Args:
        policy: The trained policy (``agents.planning.policy.load_policy``).
        rng: Draw each joint action from the policy with this generator; ``None``: greedy.
    """

    def __init__(self, policy: Policy, rng: np.random.Generator | None = None) -> None:
        self.policy, self.rng = policy, rng

    def prepare(self, problem: PlanningProblem) -> np.ndarray:
        """The planned slave nodes p_k, shape (S, N+1, 2); raise ``BadInput`` if the policy does not fit."""
        check_policy_fits(self.policy, problem)
        return np.asarray(problem.slave_nodes_m, dtype=float)

    def decide_from_belief(
        self,
        mission: np.ndarray,
        step: int,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        offsets_m: np.ndarray,
        information: info.Sym2,
    ) -> np.ndarray:
        """The joint action (M,) at node ``step`` from the masters' poses (M,) and the slaves' offsets
        m_r − p_r (S, 2) (``information`` is unused)."""
        believed_m = mission[:, step] + offsets_m  # μ_k, (S, 2)
        features = encode_features(
            x_m, y_m, heading_rad, believed_m[:, 0], believed_m[:, 1], step, self.policy.spec
        )
        return np.asarray(choose_actions(self.policy, features, self.rng)[0], dtype=np.int64)
