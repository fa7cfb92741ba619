"""Frozen, validated configuration of the vehicles, sensors, filters and planners.

Each struct is one table of the scenario TOML; ``eval.scenario`` composes them.  Angles are degrees only
where the key says ``_deg``; everything else is metres, seconds and radians.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from channel.acoustic.config import ChannelConfig, packet_duration_s, slot_offsets_s
from channel.acoustic.link_noise import FilterRangeNoiseConfig
from channel.acoustic.sound_speed import Depth, SoundSpeedConfig
from common.errors import BadInput

#: Every float of a scenario is finite: at most ``MAX_MAGNITUDE`` in size (no ``inf``).
MAX_MAGNITUDE = 1e9
Positive = Annotated[float, msgspec.Meta(gt=0.0, le=MAX_MAGNITUDE)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0, le=MAX_MAGNITUDE)]
#: A physical length: at least a millimetre.
Length = Annotated[float, msgspec.Meta(ge=1e-3, le=MAX_MAGNITUDE)]
#: Smallest non-zero noise standard deviation (metres or radians): a smaller one's variance underflows.
MIN_STD = 1e-6
#: A vehicle's speed through the water, m/s (AUVs: a few m/s; 100 m/s is far beyond any).
VehicleSpeed = Annotated[float, msgspec.Meta(gt=0.0, le=100.0)]
Finite = Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)]
Name = Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,63}\Z")]  # \Z: "$" admits a final newline
Point = tuple[Finite, Finite]

_STRUCT = {"frozen": True, "kw_only": True, "forbid_unknown_fields": True}


class MissionConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[mission]``: N acoustic cycles of ``dt`` seconds.

    Attributes:
        steps: Number of acoustic cycles N (nodes 1..N are evaluated).
        dt: Cycle length Δt, seconds.
    """

    steps: Annotated[int, msgspec.Meta(ge=1, le=100_000)] = 100
    dt: Positive = 10.0


class StraightPath(msgspec.Struct, tag_field="kind", tag="straight", **_STRUCT):  # type: ignore[call-arg]
    """A straight line on the vehicle's ``heading_deg``."""


class SinusoidPath(msgspec.Struct, tag_field="kind", tag="sinusoid", **_STRUCT):  # type: ignore[call-arg]
    """Heading ψ(t) = ψ0 + amplitude·sin(2πt / period).

    Attributes:
        amplitude_deg: Heading swing about the base course, degrees.
        period_s: Period of the swing, seconds.
    """

    amplitude_deg: Annotated[float, msgspec.Meta(ge=0.0, le=180.0)] = 30.0
    period_s: Positive = 250.0


class LawnmowerPath(msgspec.Struct, tag_field="kind", tag="lawnmower", **_STRUCT):  # type: ignore[call-arg]
    """Boustrophedon survey: legs of ``leg_m`` along the heading, joined by ``spacing_m`` cross legs.

    Attributes:
        leg_m: Length of each survey leg, metres.
        spacing_m: Distance between adjacent legs, metres.
        turn: Side of the first cross leg, ``"left"`` or ``"right"``.
    """

    leg_m: Length = 500.0
    spacing_m: Length = 100.0
    turn: Literal["left", "right"] = "left"


class WaypointsPath(msgspec.Struct, tag_field="kind", tag="waypoints", **_STRUCT):  # type: ignore[call-arg]
    """Straight segments from the start through ``points``; the last heading is held afterwards.

    Attributes:
        points: Waypoints ``[[x, y], ...]``, metres.
    """

    points: Annotated[list[Point], msgspec.Meta(min_length=1)]


PathConfig = StraightPath | SinusoidPath | LawnmowerPath | WaypointsPath


class ConstantDepth(msgspec.Struct, tag_field="kind", tag="constant", **_STRUCT):  # type: ignore[call-arg]
    """The vehicle holds its ``depth_m``."""


class YoyoDepth(msgspec.Struct, tag_field="kind", tag="yoyo", **_STRUCT):  # type: ignore[call-arg]
    """A triangle wave about ``depth_m``: down first, at 4·amplitude / period, turning at depth_m ± amplitude
    (``agents.models.depth``).

    Attributes:
        amplitude_m: Half the excursion, metres (at most ``depth_m``: the vehicle stays in the water).
        period_s: Period of one down-and-up, seconds.
    """

    amplitude_m: Length = 50.0
    period_s: Positive = 600.0


DepthProfileConfig = ConstantDepth | YoyoDepth


class SlaveConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[[slaves]]``: a slave AUV on a pre-planned path.

    Attributes:
        name: Unique agent name (letters, digits, ``_``, ``-``).
        start: Launch position ``[x, y]``, metres.
        heading_deg: Base course, degrees counter-clockwise from east.
        speed: Speed through the water, m/s.
        path: The planned path.
        depth_m: Depth the slave holds, metres, positive down (0: the surface; ``docs/ocean.md``).
        depth_profile: How the depth changes along the path (``constant``: it does not; ``yoyo``).
    """

    name: Name
    start: Point
    heading_deg: Finite = 0.0
    speed: VehicleSpeed = 3.0
    path: PathConfig = msgspec.field(default_factory=StraightPath)
    depth_m: Depth = 0.0
    depth_profile: DepthProfileConfig = msgspec.field(default_factory=ConstantDepth)


class MasterConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[[masters]]``: a master AUV that steers by turn rate.

    Attributes:
        name: Unique agent name.
        start: Launch position ``[x, y]``, metres.
        heading_deg: Initial heading, degrees counter-clockwise from east.
        speed: Speed, m/s.
        depth_m: Depth the master holds, metres, positive down (0: at the surface).
    """

    name: Name
    start: Point
    heading_deg: Finite = 90.0
    speed: VehicleSpeed = 3.0
    depth_m: Depth = 0.0


class RangeOutlierConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[noise.range_outliers]``: multipath outliers (a reflected arrival taken for the direct one).

    With probability ``probability`` a range is long by an excess drawn uniformly from
    [``excess_min_m``, ``excess_max_m``] (on top of its Gaussian noise); the draws come from their own
    generators, so turning outliers on leaves the Gaussian noise of every run as it was.

    Attributes:
        probability: Probability that one range is an outlier, in [0, 1].
        excess_min_m: Smallest excess path of an outlier, metres.
        excess_max_m: Largest excess path of an outlier, metres (at least ``excess_min_m``).
    """

    probability: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.0
    excess_min_m: NonNegative = 50.0
    excess_max_m: NonNegative = 200.0

    def __post_init__(self) -> None:
        if self.excess_max_m < self.excess_min_m:
            raise ValueError("excess_max_m is smaller than excess_min_m")


class NoiseConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[noise]``: sensor noise of Table 1 (white, Gaussian, standard deviations).

    Attributes:
        slave_distance_std_m: Slave DVL travelled-distance noise per cycle, metres.
        slave_heading_std_rad: Slave heading measurement noise, radians.
        range_std_m: Acoustic range noise, metres.
        master_distance_std_m: Master distance noise per cycle (used when masters dead-reckon), metres.
        master_heading_std_rad: Master heading noise (used when masters dead-reckon), radians.
        masters_dead_reckon: Masters broadcast their own dead-reckoned position instead of the truth.
        range_outliers: Multipath outliers added to the slaves' ranges.
        depth_std_m: Slave depth-sensor noise per reading, metres (a slave at the surface reads 0).
        master_gps_std_m: GPS noise of a master at the surface, metres per axis (0: the master knows its
            position); such a master broadcasts its fix and σ²·I as its covariance, even when masters
            dead-reckon (submerged masters then dead-reckon and broadcast their growing covariance).
    """

    slave_distance_std_m: NonNegative = 15.0
    slave_heading_std_rad: NonNegative = 0.5
    range_std_m: NonNegative = 8.0
    master_distance_std_m: NonNegative = 0.5
    master_heading_std_rad: NonNegative = 0.1
    masters_dead_reckon: bool = False
    range_outliers: RangeOutlierConfig = msgspec.field(default_factory=RangeOutlierConfig)
    depth_std_m: NonNegative = 0.1
    master_gps_std_m: NonNegative = 0.0

    def __post_init__(self) -> None:
        for key in ("slave_distance_std_m", "slave_heading_std_rad", "range_std_m", "master_distance_std_m",
                    "master_heading_std_rad", "depth_std_m", "master_gps_std_m"):  # fmt: skip
            if 0.0 < getattr(self, key) < MIN_STD:  # its square underflows: 0 (noise off) or at least MIN_STD
                raise ValueError(f"{key} = {getattr(self, key)!r}: give 0 (no noise) or at least {MIN_STD:g}")

    def gps_std_m(self, master_depth_m: float) -> float:
        """σ of a master's GPS fixes, metres per axis: ``master_gps_std_m`` for a master at the surface, 0
        for a submerged one (or without GPS noise).  Every part that asks which masters navigate by GPS
        (their cores, the bound's master error, the planners' sensing model) asks here."""
        return self.master_gps_std_m if master_depth_m == 0.0 else 0.0


class FilterConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[filter]``: the slave's on-board estimator.

    Attributes:
        kind: Filter name in the registry (``"ekf"``, ``"dr"``, or ``"module:attr"`` of a user filter).
        delay_aware: Time each range by its acoustic time of flight (when the sound reached the slave),
            account for the slave's motion within the cycle and re-filter late ranges; off, a naive filter
            takes every range as measured when its message is handed over.
        initial_std_m: Standard deviation of the known launch position, metres.
        max_lag_cycles: Delay-aware filter: how many closed cycles a late range may reach back to be
            re-filtered; older ones are dropped and counted.
        gate_probability: χ² innovation gate of the Kalman filters (``ekf``, ``ukf``, ``gsf``): a range
            whose normalised innovation squared exceeds the one-dof χ² quantile of this probability is
            rejected and counted; 1 (the default) uses every range.
        particles: Particle count of the ``pf`` filter.
        assumed_sound_speed_mps: Sound speed the slaves assume to turn time of flight into range, m/s;
            0 (the default) assumes ``assumed_sound_speed`` where it is a profile, else the true water
            (``environment.sound_speed``, the channel's ``sound_speed_mps`` where that is constant: no
            mismatch).
        assumed_sound_speed: A profile the slaves assume instead (``kind = "profile"`` or
            ``"mackenzie"``, as ``[environment.sound_speed]``); its range is the time of flight times the
            profile's harmonic-mean speed between the master's and the slave's depths.
        slant: Range model of the filter: ``true`` (the default), h(x) = √(dx² + dy² + dz²) with dz
            from the master's depth and the slave's measured depth; ``false`` treats every range as
            horizontal (the bias of a filter that ignores depth).
        debias_odometry: Predict with the unbiased conversion of model A's increment, e^(σ_ψ²/2)·u, and
            its covariance (``agents.models.odometry``) instead of u and the linearised Q; every filter
            kind alike.  Off (the default), the filter takes u and Q as before.
        range_noise: The range noise the filter assumes (``channel.acoustic.link_noise``): a fixed R of
            ``noise.range_std_m``² (the default) or σ_r² of the link budget at each measured range.
        master_uncertainty: Inflate each range's R by the covariance its master broadcasts, projected on
            the line of sight (d_hᵀ P d_h / r², d_h the horizontal offset to the master, r the slant range);
            off (the default), the broadcast position is taken as exact.
        clock: The slave's modem clock in the filter (``docs/ocean/clocks.md``): ``"none"`` (the default,
            the plain EKF), ``"offset"`` (an offset state b, s) or ``"offset-drift"`` (b and a drift d, ppm),
            each range modelled as ρ + c·(b + d·t) against masters whose clocks are synchronised; needs
            ``kind = "ekf"`` (the ``dr`` method still runs).
        clock_offset_std_s: Prior standard deviation of the clock offset, seconds.
        clock_drift_std_ppm: Prior standard deviation of the clock drift, ppm.
    """

    kind: str = "ekf"
    delay_aware: bool = True
    initial_std_m: Positive = 1.0
    max_lag_cycles: Annotated[int, msgspec.Meta(ge=0, le=10_000)] = 10
    gate_probability: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 1.0
    particles: Annotated[int, msgspec.Meta(ge=10, le=1_000_000)] = 2000
    assumed_sound_speed_mps: Annotated[float, msgspec.Meta(ge=0.0, le=1e5)] = 0.0
    debias_odometry: bool = False
    assumed_sound_speed: SoundSpeedConfig = msgspec.field(default_factory=SoundSpeedConfig)
    slant: bool = True
    range_noise: FilterRangeNoiseConfig = msgspec.field(default_factory=FilterRangeNoiseConfig)
    master_uncertainty: bool = False
    clock: Literal["none", "offset", "offset-drift"] = "none"
    clock_offset_std_s: Annotated[float, msgspec.Meta(gt=0.0, le=10.0)] = 0.01
    clock_drift_std_ppm: Annotated[float, msgspec.Meta(gt=0.0, le=1000.0)] = 20.0

    def __post_init__(self) -> None:
        from agents.registry import check_filter_name  # the registry imports no config: no cycle

        check_filter_name(self.kind)
        if self.clock != "none" and self.kind not in ("ekf", "dr"):  # dr: the method that ignores ranges
            raise BadInput(f"filter.clock = {self.clock!r} needs filter.kind = 'ekf' (got {self.kind!r})")
        if self.assumed_sound_speed_mps > 0.0 and self.assumed_sound_speed.kind != "constant":
            raise ValueError("assumed_sound_speed: no effect with assumed_sound_speed_mps > 0 (give one of the two)")


class MdpConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[mdp]``: actions and state discretisation of Table 2 and eq. (28).

    Attributes:
        actions_rps: Turn rates a master may hold for one cycle, rad/s.
        heading_bins: Number of equal heading bins over 360°.
        range_edges_m: Inner edges of the master–slave range bins, metres.
        angle_edges_deg: Inner edges of the subtended-angle bins over [0°, 90°], degrees.
        time_bins: Mission phases in the state (node k falls in phase ⌊k·time_bins/N⌋).  ``1`` is the
            paper's Table 2 (no time in the state); more phases stop one state standing for distant times
            (aliasing), and ``N`` makes the state hold the node index itself.
    """

    actions_rps: Annotated[
        list[Annotated[float, msgspec.Meta(ge=-1.0, le=1.0)]], msgspec.Meta(min_length=1)
    ] = msgspec.field(default_factory=lambda: [-0.08, -0.05, -0.03, 0.0, 0.03, 0.05, 0.08])
    heading_bins: Annotated[int, msgspec.Meta(ge=1, le=360)] = 12
    range_edges_m: list[Positive] = msgspec.field(default_factory=lambda: [100.0, 700.0])
    angle_edges_deg: list[Annotated[float, msgspec.Meta(gt=0.0, lt=90.0)]] = msgspec.field(
        default_factory=lambda: [30.0, 60.0]
    )
    time_bins: Annotated[int, msgspec.Meta(ge=1, le=100_000)] = 1


class BaselineConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[baselines]``: parameters of the hand-made master planners.

    Attributes:
        zigzag_course_deg: Centre course of the zigzag, degrees; left out, the slaves' mean course (the
            direction of the fleet's summed planned displacement), so the zigzag sweeps across whatever
            course the slaves hold.
        zigzag_amplitude_deg: Swing of each leg about the centre course, degrees.
        zigzag_leg_steps: Cycles per zigzag leg.

    The other baselines take no parameters: ``straight`` holds each master's initial heading (the action
    nearest zero turn rate), ``random`` draws every action uniformly from the planner's generator.
    """

    zigzag_course_deg: Finite | None = None
    zigzag_amplitude_deg: Annotated[float, msgspec.Meta(ge=0.0, le=180.0)] = 45.0
    zigzag_leg_steps: Annotated[int, msgspec.Meta(ge=1)] = 10


Speed = Annotated[float, msgspec.Meta(ge=-10.0, le=10.0)]


class ReportsConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[reports]``: the slaves' acoustic reports of their own estimate (``docs/closed_loop.md``).

    Attributes:
        enabled: Every slave sends a report (estimate, covariance, time) in its own TDMA slot.
        period_cycles: A report every this many cycles (at the nodes k with k mod period = 0, k ≥ 1).
    """

    enabled: bool = False
    period_cycles: Annotated[int, msgspec.Meta(ge=1, le=100_000)] = 1


class GuidanceConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[guidance]``: how a slave's true track follows its planned path.

    Attributes:
        mode: ``"plan"`` (the true path through the water is the planned one) or ``"estimate"``
            (line-of-sight path following along the planned track, acting on the slave's own
            estimate, so the true track departs from the plan by the navigation error).
        lookahead_m: Line-of-sight lookahead distance along the planned track, metres.
        max_turn_rate_rps: Largest turn rate the controller commands, rad/s.
    """

    mode: Literal["plan", "estimate"] = "plan"
    lookahead_m: Annotated[float, msgspec.Meta(gt=0.0, le=1e6)] = 50.0
    max_turn_rate_rps: Annotated[float, msgspec.Meta(gt=0.0, le=10.0)] = 0.1


class CurrentConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[environment.current]``: the ocean current every vehicle drifts with (uniform in space).

    Attributes:
        kind: ``"none"``, ``"constant"`` (``east_mps``, ``north_mps``) or ``"tidal"`` (velocity
            amplitude·sin(2πt / period) along ``direction_deg``).
        east_mps: Constant current, east component, m/s.
        north_mps: Constant current, north component, m/s.
        amplitude_mps: Tidal current amplitude, m/s.
        period_s: Tidal period, seconds (M2: 44714 s).
        direction_deg: Direction the tidal current flows towards at its positive phase, degrees
            counter-clockwise from east.
    """

    kind: Literal["none", "constant", "tidal"] = "none"
    east_mps: Speed = 0.0
    north_mps: Speed = 0.0
    amplitude_mps: Annotated[float, msgspec.Meta(ge=0.0, le=10.0)] = 0.0
    period_s: Annotated[float, msgspec.Meta(gt=0.0, le=1e7)] = 44714.0
    direction_deg: Finite = 0.0


class EnvironmentConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """``[environment]``: the water the vehicles move through.

    Attributes:
        current: The ocean current.
        sound_speed: Sound speed at each depth (``channel.acoustic.sound_speed``).
        sea_floor_m: Depth of the sea floor, metres (0, the default: not given); no vehicle may be
            deeper.
    """

    current: CurrentConfig = msgspec.field(default_factory=CurrentConfig)
    sound_speed: SoundSpeedConfig = msgspec.field(default_factory=SoundSpeedConfig)
    sea_floor_m: Depth = 0.0


def check_depths(
    environment: EnvironmentConfig, masters: list[MasterConfig], slaves: list[SlaveConfig]
) -> None:
    """Every vehicle in the water: a yo-yo stays below the surface, every depth above the sea floor where
    one is given.

    Raises:
        BadInput: naming the vehicle's ``depth_m`` or ``depth_profile.amplitude_m``.
    """
    floor_m = environment.sea_floor_m
    for i, s in enumerate(slaves):
        if isinstance(s.depth_profile, YoyoDepth) and s.depth_profile.amplitude_m > s.depth_m:
            raise BadInput(
                f"slaves[{i}].depth_profile.amplitude_m: {s.depth_profile.amplitude_m:g} m swings the slave "
                f"above the surface (depth_m = {s.depth_m:g} m)"
            )
    if floor_m <= 0.0:
        return
    depths = [("masters", i, m.depth_m) for i, m in enumerate(masters)]
    depths += [("slaves", i, s.depth_m) for i, s in enumerate(slaves)]
    for group, i, depth_m in depths:
        if depth_m > floor_m:
            raise BadInput(
                f"{group}[{i}].depth_m: {depth_m:g} m is below the sea floor "
                f"(environment.sea_floor_m = {floor_m:g} m)"
            )
    for i, s in enumerate(slaves):
        if deepest_m(s) > floor_m:
            raise BadInput(
                f"slaves[{i}].depth_profile.amplitude_m: the yo-yo reaches {deepest_m(s):g} m, below the sea "
                f"floor (environment.sea_floor_m = {floor_m:g} m; depth_m = {s.depth_m:g} m)"
            )


def deepest_m(slave: SlaveConfig) -> float:
    """The deepest a slave goes, metres."""
    profile = slave.depth_profile
    return slave.depth_m + (profile.amplitude_m if isinstance(profile, YoyoDepth) else 0.0)


def report_offsets_s(config: ChannelConfig, master_count: int, slave_count: int, dt_s: float) -> list[float]:
    """The start of every slave's report slot after the node time, seconds, in slave order.

    The ``ideal`` channel, or TDMA off: 0 (every slave reports at the node time).  Otherwise the slaves'
    slots of ``tdma.slot_s`` sit back to back just before the masters' block (``align = "end"``: so the
    masters' pings still end by the node) or just after it (``align = "start"`` or explicit offsets),
    modulo the cycle.
    """
    if config.kind == "ideal" or not config.tdma.enabled:
        return [0.0] * slave_count
    slot_s = config.tdma.slot_s
    masters = slot_offsets_s(config, master_count, dt_s)
    if config.tdma.align == "end" and not config.tdma.offsets_s:
        base = masters[0] - slave_count * slot_s
    else:
        base = max(masters) + slot_s
    return [(base + j * slot_s) % dt_s for j in range(slave_count)]


def check_report_slots(
    config: ChannelConfig, master_count: int, slave_count: int, dt_s: float, reports: ReportsConfig
) -> None:
    """With reports on and TDMA slots, every master's and slave's slot must fit in one cycle, apart.

    Raises:
        BadInput: naming ``reports.enabled``.
    """
    if not reports.enabled or config.kind == "ideal" or not config.tdma.enabled:
        return
    slot_s = config.tdma.slot_s
    starts = sorted(
        slot_offsets_s(config, master_count, dt_s) + report_offsets_s(config, master_count, slave_count, dt_s)
    )
    gaps = [b - a for a, b in zip(starts, [*starts[1:], starts[0] + dt_s], strict=True)]
    if len(starts) > 1 and min(gaps) < slot_s - 1e-9:
        raise BadInput(
            f"reports.enabled: {master_count} master and {slave_count} slave slots of {slot_s:g} s do not fit "
            f"apart in one cycle (mission.dt = {dt_s:g} s; packets of {packet_duration_s(config):g} s)"
        )
