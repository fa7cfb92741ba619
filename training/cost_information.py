"""The information cost of CE training (``cost.kind = "information"``), in numpy and in torch.

Along a rollout each slave carries the information J (m⁻²) of its position, by the recursion of
``agents.estimation.information`` (the posterior Cramér–Rao bound the evaluation reports):

    J_0 = P_0⁻¹,    J_{k+1} = (Q_k + J_k⁻¹)⁻¹ + Σ_i p_i · h_i h_iᵀ / σ_r²,

Q_k the model-A odometry covariance of the slave's planned displacement over cycle k
(``agents.models.odometry.OdometryModel.chord_covariance_m2``, as the bound and the ``fim`` planner), h_i the unit vector from master i to the slave at
node k+1, σ_r the range noise and p_i the probability that master i's range reaches the slave at that
geometry: the channel's delivery probability of the master–slave range
(``channel.acoustic.delivery.delivery_probability``, the model the ``fim`` planner predicts with: the loss
model and a TDMA slot's reach), tabulated every ``DELIVERY_STEP_M`` metres and interpolated linearly in
numpy, torch and the kernel alike (``delivery_at``); 1 on the ideal channel.  The node
cost replaces the angle cost R¹ of eq. (16):

    R¹_k = Σ_slaves trace(J_k⁻¹)   (m², the predicted position variance; nodes 1..N)

Between vehicles at different depths the range is slant: h_i = (dx, dy) / √(dx² + dy² + dz²) on the
horizontal state (dz the slave's depth minus the master's, ``InformationModel.depth_m``), and p_i is taken
at the slant range, as in ``agents.estimation.information.range_information`` and the ``fim`` planner.

Where the channel draws each range's noise from its link budget (``channel.range_noise.kind = "snr"``), σ_r
depends on the range: the table then holds p(r) · σ_r² / σ_r(r)², the share of a fixed-σ range's information
that range keeps (``channel.acoustic.link_noise.range_std_m``, as ``fim`` and the bound count it).  A
master at the surface with GPS noise σ_m (``noise.master_gps_std_m``) weighs its ranges by 1 / (σ_r² + σ_m²):
its position error counted as range noise, exactly so in a flat world and a little more than its share
(horizontal / slant)² between vehicles at different depths.

and R² is the distance penalty of ``training.cost.distance_cost``.  One master serves as well as several:
every range adds information along its own direction, whatever the other masters do.

The recursion itself is written once, in ``agents.estimation.information``: the numpy cost calls it, the
torch cost calls the same closed forms on tensors (only the range term is restated for torch: numpy's
masked division has no torch twin), and ``training.kernel_information`` restates it in scalars, tested
equal (``tests/test_information_cost.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.estimation import information as info
from agents.models.odometry import OdometryModel
from agents.planning.planners import PlanningProblem
from channel.acoustic.delivery import DELIVERY_GRID_MAX_M, delivery_probability
from channel.acoustic.link_noise import drawn_budget, range_std_array_m
from common.errors import BadInput
from training.config import CostConfig
from training.cost import depth_offsets_m, distance_cost, ordered_sum, slant_ranges_m

DELIVERY_STEP_M = 1.0  # the delivery probability's table spacing (a fifth of the loss model's own)


@dataclass(frozen=True)
class InformationModel:
    """What the information cost predicts a slave's localisation with, for one planning problem.

    Attributes:
        initial_m2: J_0 = P_0⁻¹ of every slave as the components (a, b, c) of [[a, b], [b, c]], (S, 3), m⁻².
        process_m2: Q_k of every slave over cycles k = 0..N-1 as components, (N, S, 3), m².
        weights_per_m2: 1 / (σ_r² + σ_m²) of every master (σ_m its GPS noise, 0 without), (M,), m⁻².
        delivery: The delivery probability of a ping (times the link's σ_r² / σ_r(r)² where it sets the noise) at ranges 0, ``DELIVERY_STEP_M``, 2·``DELIVERY_STEP_M``
            .. metres (held beyond the last), (G,); empty: every ping is delivered (the ideal channel).
        depth_m: Slave depth − master depth of every pair at nodes 0..N, (N+1, M, S), metres
            (``training.cost.depth_offsets_m``); shape (0, 0, 0): the flat world.
    """

    initial_m2: np.ndarray
    process_m2: np.ndarray
    weights_per_m2: np.ndarray
    delivery: np.ndarray = field(default_factory=lambda: np.zeros(0))
    depth_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)))

    def depth_at(self, node: int) -> np.ndarray | None:
        """The depth offsets (M, S) at ``node``, ``None`` in the flat world."""
        return None if self.depth_m.shape[0] == 0 else self.depth_m[node]


def information_model(problem: PlanningProblem) -> InformationModel:
    """The model of ``problem``'s slaves from its sensing model (planned displacements, noise, launch std).

    Each range counts with the channel's delivery probability at its length (``delivery_table``).

    Raises:
        BadInput: the problem carries no sensing model.
    """
    sensing = problem.sensing
    if sensing is None:
        raise BadInput("cost.kind: 'information' needs the scenario's noise and filter (a problem with sensing)")
    nodes = np.asarray(problem.slave_nodes_m, dtype=float)  # (S, N+1, 2)
    odometry = OdometryModel(sensing.distance_std_m, sensing.heading_std_rad)
    q = info.sym2(
        np.array([[odometry.chord_covariance_m2(chord) for chord in slave] for slave in np.diff(nodes, axis=1)])
    )  # (S, N) components
    process = np.stack([q.a, q.b, q.c], axis=-1).transpose(1, 0, 2)  # (N, S, 3)
    initial = np.zeros((nodes.shape[0], 3))
    initial[:, 0] = initial[:, 2] = 1.0 / sensing.initial_std_m**2
    masters = len(problem.master_names)
    master_m2 = np.asarray(sensing.master_position_var_m2 or (0.0,) * masters, dtype=float)
    weights = 1.0 / (info.range_variance_m2(sensing.range_std_m) + master_m2)
    depth = depth_offsets_m(problem)
    return InformationModel(
        initial, np.ascontiguousarray(process), weights, delivery_table(problem),
        np.zeros((0, 0, 0)) if depth is None else depth,
    )  # fmt: skip


def delivery_table(problem: PlanningProblem) -> np.ndarray:
    """The delivery probability of ``problem``'s channel at ranges 0, ``DELIVERY_STEP_M``, .. up to the loss
    model's table end, (G,); empty where every ping is delivered (``delivery_probability`` is ``None``)."""
    assert problem.sensing is not None
    probability = delivery_probability(problem.sensing.channel, len(problem.master_names))
    if probability is None:
        return np.zeros(0)
    grid_m = np.arange(0.0, DELIVERY_GRID_MAX_M + DELIVERY_STEP_M, DELIVERY_STEP_M)
    table = probability(grid_m)
    budget = drawn_budget(problem.sensing.channel)
    if budget is not None:  # each range's own σ_r(r): its share of a fixed-σ range's information
        table = table * (info.range_variance_m2(problem.sensing.range_std_m) / range_std_array_m(budget, grid_m) ** 2)
    return np.ascontiguousarray(table, dtype=float)


def delivery_at(range_m: Any, table: Any, xp: Any = np) -> Any:
    """The delivery probability at ``range_m`` from ``table`` (``InformationModel.delivery``, non-empty):
    p[k] + (u − k)(p[k+1] − p[k]), u = r / ``DELIVERY_STEP_M``, k = ⌊u⌋, held at the table's last entry
    beyond it (the kernel's ``delivery_at`` to the last bit)."""
    last = table.shape[0] - 1
    u = range_m / DELIVERY_STEP_M
    k = xp.clip(xp.floor(u), 0, last)
    fraction = xp.where(k >= last, 0.0, u - k)
    lo = k.long() if xp is not np else k.astype(np.int64)
    hi = xp.clip(lo + 1, 0, last)
    return table[lo] + fraction * (table[hi] - table[lo])


def _components(array: Any, xp: Any) -> info.Sym2:
    """A (..., 3) array as a ``Sym2`` of views."""
    if xp is np:
        return info.Sym2(array[..., 0], array[..., 1], array[..., 2])
    return info.Sym2(*array.unbind(-1))


def _range_terms_torch(dx: Any, dy: Any, weights: Any, dz: Any = None) -> info.Sym2:
    """``information.range_information`` in torch: w_i · h hᵀ per pair, zero where master and slave coincide
    horizontally (``dz`` the pairs' depth offsets, ``None`` in the flat world)."""
    import torch

    norm2 = dx * dx + dy * dy
    if dz is not None:
        norm2 = norm2 + dz * dz
    scale = torch.where(norm2 > 0.0, weights / torch.where(norm2 > 0.0, norm2, 1.0), 0.0)
    return info.Sym2(scale * dx * dx, scale * dx * dy, scale * dy * dy)


def start_information(model: InformationModel, trajectories: int, xp: Any = np, device: Any = None) -> info.Sym2:
    """J_0 of every slave for ``trajectories`` trajectories, components (T, S), m⁻²."""
    initial = model.initial_m2 if xp is np else xp.as_tensor(model.initial_m2, dtype=xp.float64, device=device)
    return info.Sym2(*(xp.broadcast_to(c, (trajectories, initial.shape[0])) for c in _components(initial, xp)))


def information_node(
    information: info.Sym2,
    master_x_m: Any,
    master_y_m: Any,
    slave_x_m: Any,
    slave_y_m: Any,
    process_m2: Any,
    weights_per_m2: Any,
    xp: Any = np,
    delivery: Any = None,
    depth_m: Any = None,
) -> tuple[info.Sym2, Any]:
    """One node of the recursion for every trajectory: the new J (T, S) and R¹ = Σ_slaves trace(J⁻¹) (T,), m².

    Args:
        information: J of every trajectory and slave at the previous node, components (T, S), m⁻².
        master_x_m, master_y_m: Master positions at this node, (T, M), metres.
        slave_x_m, slave_y_m: Slave positions at this node, (S,), metres.
        process_m2: Q of the cycle that ends at this node, components (S, 3), m².
        weights_per_m2: 1 / σ_r² per master (M,), m⁻².
        xp: ``np`` or ``torch`` (arrays of that module).
        delivery: ``InformationModel.delivery`` (each range weighted by its delivery probability); ``None``
            or empty: every ping delivered.
        depth_m: Slave − master depth of every pair at this node (M, S), metres; ``None``: the flat world.
    """
    ranges = _range_terms(master_x_m, master_y_m, slave_x_m, slave_y_m, weights_per_m2, xp, delivery, depth_m)
    information = info.information_step(information, _components(process_m2, xp), ranges)
    return information, ordered_sum(info.trace_of_inverse_m2(information), xp)


def trace_costs(
    master_x_m: Any, master_y_m: Any, slave_x_m: Any, slave_y_m: Any, model: InformationModel, xp: Any = np
) -> Any:
    """R¹_k = Σ_slaves trace(J_k⁻¹) at nodes k = 1..N of every trajectory, (N, T), m².

    Args:
        master_x_m, master_y_m: Master positions at nodes 0..N of T trajectories, (N+1, T, M), metres.
        slave_x_m, slave_y_m: Planned slave positions at nodes 0..N, (N+1, S), metres.
        model: The slaves' information model (numpy arrays; moved to the tensors' device for torch).
        xp: ``np`` (the numpy recursion of ``agents.estimation.information``) or ``torch``.

    Returns:
        The cost per node; a NaN (a broken geometry) becomes +inf, as in ``training.cost.node_costs``.
    """
    n, t = master_x_m.shape[0] - 1, master_x_m.shape[1]
    if xp is np:
        process, weights, delivery = model.process_m2, model.weights_per_m2, model.delivery
        depth = None if model.depth_m.shape[0] == 0 else model.depth_m
        out = np.empty((n, t))
        j = start_information(model, t)
    else:
        dev = master_x_m.device
        process, weights, delivery = (
            xp.as_tensor(a, dtype=xp.float64, device=dev) for a in (model.process_m2, model.weights_per_m2, model.delivery)
        )
        depth = None if model.depth_m.shape[0] == 0 else xp.as_tensor(model.depth_m, dtype=xp.float64, device=dev)
        out = xp.empty((n, t), dtype=xp.float64, device=dev)
        j = start_information(model, t, xp, dev)
    for k in range(1, n + 1):
        j, out[k - 1] = information_node(
            j, master_x_m[k], master_y_m[k], slave_x_m[k], slave_y_m[k], process[k - 1], weights, xp, delivery,
            None if depth is None else depth[k],
        )
    inf = float("inf")
    return xp.nan_to_num(out, nan=inf, posinf=inf)


def _range_terms(
    mx: Any, my: Any, sx: Any, sy: Any, weights: Any, xp: Any, delivery: Any = None, depth_m: Any = None
) -> info.Sym2:
    """Σ_i p_i h_i h_iᵀ / σ_r² of every (trajectory, slave) at one node: masters (T, M), slaves (S,) → (T, S).

    ``depth_m`` (M, S): the pairs' depth offsets (slant ranges), ``None`` in the flat world.
    """
    lossy = delivery is not None and delivery.shape[0] > 0
    dz = None if depth_m is None else depth_m.T[None]  # (1, S, M), as the pairs (T, S, M)
    if xp is np:
        slave = np.stack([sx, sy], axis=-1)[None, :, None, :]  # (1, S, 1, 2)
        master = np.stack([mx, my], axis=-1)[:, None, :, :]  # (T, 1, M, 2)
        if lossy:
            dx, dy = slave[..., 0] - master[..., 0], slave[..., 1] - master[..., 1]
            norm2 = dx * dx + dy * dy if dz is None else dx * dx + dy * dy + dz * dz
            weights = weights * delivery_at(np.sqrt(norm2), delivery)
        # σ_r = 1: the weights hold p_i / σ_r²
        terms = info.range_information(slave, master, 1.0, weights, 0.0 if dz is None else dz)
    else:
        dx, dy = sx[None, :, None] - mx[:, None, :], sy[None, :, None] - my[:, None, :]
        if lossy:
            norm2 = dx * dx + dy * dy if dz is None else dx * dx + dy * dy + dz * dz
            weights = weights * delivery_at(xp.sqrt(norm2), delivery, xp)
        terms = _range_terms_torch(dx, dy, weights, dz)
    return info.Sym2(*(ordered_sum(c, xp) for c in terms))


def information_node_costs(
    master_x_m: Any,
    master_y_m: Any,
    slave_x_m: Any,
    slave_y_m: Any,
    ranges_m: Any,
    model: InformationModel,
    cost: CostConfig,
    xp: Any = np,
) -> tuple[Any, Any]:
    """``(R¹, R²)`` of the information cost at nodes 1..N, (N, T) each.

    ``ranges_m`` (N+1, T, M, S) is the rollout's horizontal geometry (for the distance penalty R², on the
    slant ranges of ``model.depth_m``); the other
    arguments are those of ``trace_costs``.
    """
    r1 = trace_costs(master_x_m, master_y_m, slave_x_m, slave_y_m, model, xp)
    depth = None if model.depth_m.shape[0] == 0 else model.depth_m[1:, None]  # (N, 1, M, S)
    if depth is not None and xp is not np:
        depth = xp.as_tensor(depth, dtype=xp.float64, device=ranges_m.device)
    r2 = distance_cost(slant_ranges_m(ranges_m[1:], depth, xp), cost, xp)
    inf = float("inf")
    return r1, xp.nan_to_num(r2, nan=inf, posinf=inf)
