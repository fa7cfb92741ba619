"""Named modem parameter sets for ``channel.modem.preset``.

A preset fills the modem keys a scenario leaves out — carrier, band, bit rate, packet length (so the
packet duration), source level — and the TDMA slot length; a key the scenario writes overrides it.
``docs/estimation.md`` ("Modem presets") gives the source of every value.  ``none`` holds cenav's generic
defaults.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ModemPreset:
    """One modem parameter set.

    Attributes:
        frequency_khz: Carrier (centre of the band), kHz.
        bandwidth_hz: Signal band, Hz.
        bit_rate_bps: Bit rate of a packet, bit/s.
        packet_bits: Bits of one ping packet; the packet lasts packet_bits / bit_rate_bps seconds.
        source_level_db: Source level, dB re 1 µPa at 1 m.
        slot_s: TDMA slot: one packet plus the propagation to the modem's working range, seconds.
    """

    frequency_khz: float
    bandwidth_hz: float
    bit_rate_bps: float
    packet_bits: int
    source_level_db: float
    slot_s: float

    @property
    def packet_duration_s(self) -> float:
        """packet_bits / bit_rate_bps, seconds."""
        return self.packet_bits / self.bit_rate_bps


PRESETS: dict[str, ModemPreset] = {
    "none": ModemPreset(
        frequency_khz=12.0,
        bandwidth_hz=5000.0,
        bit_rate_bps=1000.0,
        packet_bits=256,
        source_level_db=170.0,
        slot_s=1.5,
    ),
    # WHOI Micro-Modem, PSK in its 25 kHz band: 5 kHz band, a 6-frame PSK packet at ~490 bit/s lasting
    # 3.25 s with probe and null; slot: the packet + 1.25 s (1.9 km at 1500 m/s).
    "whoi-micromodem-psk": ModemPreset(
        frequency_khz=25.0,
        bandwidth_hz=5000.0,
        bit_rate_bps=490.0,
        packet_bits=1592,
        source_level_db=185.0,
        slot_s=4.5,
    ),
    # Newcastle NM3-class low-cost modem: 24-32 kHz, 640 bit/s, 64-byte messages, ~168 dB; slot: the
    # packet + 1.4 s (2.1 km).
    "nm3": ModemPreset(
        frequency_khz=28.0,
        bandwidth_hz=8000.0,
        bit_rate_bps=640.0,
        packet_bits=512,
        source_level_db=168.0,
        slot_s=2.2,
    ),
    # EvoLogics S2C R 18/34-class high-rate modem: 18-34 kHz, up to 13.9 kbit/s, 3.5 km; slot: the
    # packet + 2.4 s (3.6 km).
    "evologics-s2c-18-34": ModemPreset(
        frequency_khz=26.0,
        bandwidth_hz=16000.0,
        bit_rate_bps=13900.0,
        packet_bits=512,
        source_level_db=180.0,
        slot_s=2.5,
    ),
}
