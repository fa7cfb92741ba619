"""Range noise from the link budget: the σ of a range from the received SNR of the ranging signal.

A modem times the first arrival of a known signal by matched filtering; the Cramér–Rao bound of that
arrival time in white Gaussian noise is

    σ_τ = 1 / (2π · β · √(2 · E/N₀)),    E/N₀ = SNR · B · T,

with β the RMS bandwidth of the signal, B its band, T its duration and SNR the in-band signal-to-noise
ratio of the passive sonar equation (``physics.snr_db``: source level − transmission loss along the
path − noise in the band, less an implementation loss for what a real detector gives away against the
bound).  For a signal of flat spectrum over B, β = B / √12.  The range error is σ_CRB = c·σ_τ, and the
range noise is

    σ_r = √(σ_floor² + σ_CRB²),

the floor standing for what the bound leaves out (multipath, sampling, the sound-speed fine structure).
The bound holds above the detection threshold; below it a matched filter's errors jump to side lobes
(the threshold effect), and such a weak packet is what the ``snr`` loss model loses.  ``range_std_m`` is
the one function every caller uses: the acoustic channel (the truth), a slave filter's R (its own,
possibly mismatched, parameters) and the channel-aware bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Protocol

import msgspec
import numpy as np

from channel.acoustic.physics import snr_db, transmission_loss_db

MAX_VALUE = 1e9
_STRUCT = {"frozen": True, "kw_only": True, "forbid_unknown_fields": True}

Positive = Annotated[float, msgspec.Meta(gt=0.0, le=MAX_VALUE)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0, le=MAX_VALUE)]
Decibel = Annotated[float, msgspec.Meta(ge=-400.0, le=400.0)]
RangeNoiseKind = Literal["fixed", "snr"]

FLAT_SPECTRUM_RMS_FACTOR = 1.0 / math.sqrt(12.0)
"""β / B of a signal whose spectrum is flat over its band B (the RMS bandwidth about the carrier)."""


class RangeNoiseConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """How the acoustic channel draws range noise (``[channel.range_noise]``).

    Attributes:
        kind: ``"fixed"`` (the slaves' ranges carry ``noise.range_std_m``, as on the ideal channel) or
            ``"snr"`` (each range's σ follows the SNR of its path: ``range_std_m``).
        bandwidth_hz: Band B of the ranging signal, Hz; left out, the modem's ``bandwidth_hz``.
        duration_s: Duration T of the ranging signal, seconds.
        implementation_loss_db: SNR a real detector loses against the bound, dB.
        floor_m: σ_floor, metres: the range noise at any SNR.
    """

    kind: RangeNoiseKind = "fixed"
    bandwidth_hz: Positive | None = None
    duration_s: Positive = 0.01
    implementation_loss_db: Annotated[float, msgspec.Meta(ge=0.0, le=400.0)] = 0.0
    floor_m: NonNegative = 0.5


class FilterRangeNoiseConfig(msgspec.Struct, **_STRUCT):  # type: ignore[call-arg]
    """The range noise a slave filter assumes (``[filter.range_noise]``): its R per range.

    ``kind = "snr"`` takes the channel's link budget (``[channel.modem]``, ``[channel.range_noise]``)
    and replaces the keys given here, so a filter can hold a mismatched model (a quieter sea, a louder
    source, another floor).

    Attributes:
        kind: ``"fixed"`` (R = ``noise.range_std_m``², the default) or ``"snr"`` (R = σ_r² of
            ``range_std_m`` at the measured range).
        source_level_db, noise_level_db, frequency_khz, spreading_factor: Override the modem's, in its
            units (dB re 1 µPa at 1 m, dB re 1 µPa²/Hz, kHz, k).
        bandwidth_hz, duration_s, implementation_loss_db, floor_m: Override ``[channel.range_noise]``'s.
    """

    kind: RangeNoiseKind = "fixed"
    source_level_db: Decibel | None = None
    noise_level_db: Decibel | None = None
    frequency_khz: Annotated[float, msgspec.Meta(gt=0.0, le=1000.0)] | None = None
    spreading_factor: Annotated[float, msgspec.Meta(ge=0.0, le=4.0)] | None = None
    bandwidth_hz: Positive | None = None
    duration_s: Positive | None = None
    implementation_loss_db: Annotated[float, msgspec.Meta(ge=0.0, le=400.0)] | None = None
    floor_m: NonNegative | None = None


ASSUMED_KEYS = (
    "source_level_db", "noise_level_db", "frequency_khz", "spreading_factor", "bandwidth_hz", "duration_s",
    "implementation_loss_db", "floor_m",
)  # fmt: skip
"""The keys of ``FilterRangeNoiseConfig`` that replace the channel's in a filter's budget."""


class ChannelConfig(Protocol):
    """What the budget reads of ``channel.acoustic.config.ChannelConfig`` (which imports this module)."""

    @property
    def modem(self) -> Any:
        """``[channel.modem]``."""

    @property
    def range_noise(self) -> RangeNoiseConfig:
        """``[channel.range_noise]``."""

    @property
    def sound_speed_mps(self) -> float:
        """The channel's speed of sound, m/s."""

    @property
    def kind(self) -> str:
        """``"ideal"`` or ``"acoustic"``."""


@dataclass(frozen=True)
class LinkBudget:
    """Every parameter of the range-noise model, resolved (units in the names).

    Attributes:
        source_level_db: Source level, dB re 1 µPa at 1 m.
        noise_level_db: Ambient noise spectral level, dB re 1 µPa²/Hz.
        frequency_khz: Carrier, kHz (Thorp absorption).
        spreading_factor: k of TL = k·10·log₁₀ r + α r.
        bandwidth_hz: Band B of the ranging signal, Hz.
        duration_s: Its duration T, seconds.
        implementation_loss_db: SNR lost against the bound, dB.
        floor_m: σ_floor, metres.
        sound_speed_mps: c turning σ_τ into metres, m/s.
    """

    source_level_db: float
    noise_level_db: float
    frequency_khz: float
    spreading_factor: float
    bandwidth_hz: float
    duration_s: float
    implementation_loss_db: float
    floor_m: float
    sound_speed_mps: float

    def __post_init__(self) -> None:
        """Refuse a budget no range can be computed from (one line naming the parameter)."""
        for key in ("bandwidth_hz", "duration_s", "sound_speed_mps"):
            value = getattr(self, key)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{key} = {value!r}: must be a positive, finite number")
        for key in ("source_level_db", "noise_level_db", "frequency_khz", "spreading_factor",
                    "implementation_loss_db", "floor_m"):  # fmt: skip
            value = getattr(self, key)
            if not math.isfinite(value):
                raise ValueError(f"{key} = {value!r}: must be finite")
        if self.floor_m < 0.0 or self.frequency_khz <= 0.0 or self.spreading_factor < 0.0:
            raise ValueError("floor_m and spreading_factor must be ≥ 0, frequency_khz > 0")


def received_snr_db(budget: LinkBudget, path_m: float) -> float:
    """In-band SNR of the ranging signal after ``path_m`` metres of sound path, less the implementation
    loss, dB."""
    tl_db = transmission_loss_db(path_m, budget.frequency_khz, budget.spreading_factor)
    band_snr_db = snr_db(budget.source_level_db, tl_db, budget.noise_level_db, budget.bandwidth_hz)
    return band_snr_db - budget.implementation_loss_db


def arrival_time_std_s(snr_linear: float, bandwidth_hz: float, duration_s: float) -> float:
    """Cramér–Rao bound of the arrival time of a flat-spectrum signal, seconds:
    1 / (2π β √(2 SNR B T)) with β = B / √12 (``inf`` at SNR 0)."""
    energy_to_noise = snr_linear * bandwidth_hz * duration_s
    if energy_to_noise <= 0.0:
        return math.inf
    beta_hz = bandwidth_hz * FLAT_SPECTRUM_RMS_FACTOR
    return 1.0 / (2.0 * math.pi * beta_hz * math.sqrt(2.0 * energy_to_noise))


def range_std_m(budget: LinkBudget, path_m: float) -> float:
    """σ_r of a range over ``path_m`` metres of (slant) sound path, metres: √(σ_floor² + (c·σ_τ)²).

    The one range-noise model: the channel draws with it, a filter's R and the bound read it.
    """
    snr_linear = 10.0 ** (received_snr_db(budget, path_m) / 10.0)
    crb_m = budget.sound_speed_mps * arrival_time_std_s(snr_linear, budget.bandwidth_hz, budget.duration_s)
    return math.hypot(budget.floor_m, crb_m)


def range_std_array_m(budget: LinkBudget, paths_m: np.ndarray) -> np.ndarray:
    """``range_std_m`` of every path of an array (any shape), metres: for a planner's batch of ranges."""
    paths = np.asarray(paths_m, dtype=float)
    return np.array([range_std_m(budget, float(r)) for r in paths.reshape(-1)]).reshape(paths.shape)


def channel_budget(channel: ChannelConfig) -> LinkBudget:
    """The link budget of the channel's modem and ``[channel.range_noise]`` (the truth's)."""
    modem, noise = channel.modem, channel.range_noise
    return LinkBudget(
        source_level_db=modem.source_level_db,
        noise_level_db=modem.noise_level_db,
        frequency_khz=modem.frequency_khz,
        spreading_factor=modem.spreading_factor,
        bandwidth_hz=modem.bandwidth_hz if noise.bandwidth_hz is None else noise.bandwidth_hz,
        duration_s=noise.duration_s,
        implementation_loss_db=noise.implementation_loss_db,
        floor_m=noise.floor_m,
        sound_speed_mps=channel.sound_speed_mps,
    )


def drawn_budget(channel: ChannelConfig) -> LinkBudget | None:
    """The budget each range's noise is drawn with (``channel.range_noise.kind = "snr"`` on the acoustic
    channel: ``channel_budget``), else ``None`` (every range has ``noise.range_std_m``)."""
    if channel.kind == "acoustic" and channel.range_noise.kind == "snr":
        return channel_budget(channel)
    return None


def filter_budget(channel: ChannelConfig, assumed: FilterRangeNoiseConfig) -> LinkBudget | None:
    """The budget a filter assumes: the channel's with ``assumed``'s keys replacing it (``None`` for a
    fixed R)."""
    if assumed.kind == "fixed":
        return None
    truth = channel_budget(channel)
    changes = {key: getattr(assumed, key) for key in ASSUMED_KEYS if getattr(assumed, key) is not None}
    return LinkBudget(**{**truth.__dict__, **changes})
