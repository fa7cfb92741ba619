"""Range noise from the link and masters that are not perfectly navigated: the studies of docs/ocean.md.

    python benchmarks/link_study.py snr [METHOD] [SEEDS]    # default: fim 20
    python benchmarks/link_study.py snr-linear [METHOD] [SEEDS]
    python benchmarks/link_study.py gps [METHOD] [SEEDS]
    python benchmarks/link_study.py sigma OUT.png            # σ_r against slant range (docs/ocean/link_sigma.png)

``snr``: the ``thermocline`` fleet on the acoustic channel, with the fixed 8 m range noise and with the
range noise of a quiet narrowband ranging ping (``LINK``), the filter's R fixed, matched or mismatched.
``snr-linear``: the same with odometry noise small enough for the linearised Q to hold (σ_ψ = 0.05 rad,
σ_d = 3 m).  ``gps``: the same fleet on the ideal channel with GPS noise of σ 0, 3 and 10 m on the surface masters,
with and without R inflated by the masters' covariance.  For each variant and slave: the ensemble RMSE
over seeds and nodes, the channel-aware bound on it (each range with its own variance), their ratio and
the average NEES (2 for a consistent filter).
"""

from __future__ import annotations

import sys

from eval.methods import make_method
from eval.metrics import aggregate, run_metrics
from eval.mission import run_inproc
from eval.scenario import load_scenario, with_overrides

LINK = [
    ("channel.modem.source_level_db", 150.0),
    ("channel.modem.noise_level_db", 75.0),
    ("channel.range_noise", {"kind": "snr", "bandwidth_hz": 100.0, "duration_s": 0.01, "floor_m": 0.5}),
]
"""A 10 ms, 100 Hz ranging ping from a 150 dB source in 75 dB re 1 µPa²/Hz of noise."""

LINEAR_ODOMETRY: list[tuple[str, object]] = [
    ("noise.slave_heading_std_rad", 0.05),
    ("noise.slave_distance_std_m", 3.0),
]
"""Odometry noise small enough for the linearised Q of the filter and the bound to hold."""

Variant = tuple[str, list[tuple[str, object]]]
SNR: list[Variant] = [
    ("fixed 8 m noise, R fixed", [("channel.kind", "acoustic")]),
    ("snr noise, R fixed (8 m)", [("channel.kind", "acoustic"), *LINK]),
    (
        "snr noise, R snr (matched)",
        [("channel.kind", "acoustic"), *LINK, ("filter.range_noise", {"kind": "snr"})],
    ),
    (
        "snr noise, R snr (noise 20 dB low)",
        [
            ("channel.kind", "acoustic"),
            *LINK,
            ("filter.range_noise", {"kind": "snr", "noise_level_db": 55.0}),
        ],
    ),
]
STUDIES: dict[str, list[Variant]] = {
    "snr": SNR,
    "snr-linear": [
        (label.replace("noise,", "noise (σ_ψ 0.05 rad, σ_d 3 m),", 1), [*LINEAR_ODOMETRY, *overrides])
        for label, overrides in SNR
    ],
    "gps": [
        ("GPS σ 0 m", []),
        ("GPS σ 3 m, no inflation", [("noise.master_gps_std_m", 3.0)]),
        ("GPS σ 3 m, R inflated", [("noise.master_gps_std_m", 3.0), ("filter.master_uncertainty", True)]),
        ("GPS σ 10 m, no inflation", [("noise.master_gps_std_m", 10.0)]),
        ("GPS σ 10 m, R inflated", [("noise.master_gps_std_m", 10.0), ("filter.master_uncertainty", True)]),
    ],
}


def sigma_figure(path: str) -> None:
    """Plot σ_r and the SNR of ``LINK`` against the slant range, with the fixed 8 m, to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from channel.acoustic.link_noise import channel_budget, range_std_array_m, received_snr_db

    scenario = with_overrides(load_scenario("thermocline"), [("channel.kind", "acoustic"), *LINK])
    budget = channel_budget(scenario.channel)
    ranges_m = np.linspace(50.0, 4000.0, 400)
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    ax.plot(ranges_m, range_std_array_m(budget, ranges_m), label="σ_r, snr model")
    ax.axhline(8.0, color="grey", linestyle="--", label="fixed σ_r = 8 m")
    ax.set_xlabel("slant range (m)")
    ax.set_ylabel("range noise σ_r (m)")
    snr = ax.twinx()
    snr.plot(ranges_m, [received_snr_db(budget, float(r)) for r in ranges_m], color="tab:orange", alpha=0.6)
    snr.set_ylabel("SNR (dB)", color="tab:orange")
    ax.legend(loc="upper left")
    ax.set_title("10 ms, 100 Hz ping, SL 150 dB, NL 75 dB")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str]) -> None:
    """Print one Markdown table of the study ``argv[0]`` (or write the σ figure)."""
    if argv and argv[0] == "sigma":
        sigma_figure(argv[1] if len(argv) > 1 else "link_sigma.png")
        return
    study = argv[0] if argv else "snr"
    method_name = argv[1] if len(argv) > 1 else "fim"
    seeds = int(argv[2]) if len(argv) > 2 else 20
    print(f"{study}: thermocline, {method_name}, {seeds} seeds")
    print("| variant | slave | ensemble RMSE (m) | channel bound (m) | RMSE / bound | average NEES |")
    print("|---|---|---|---|---|---|")
    for label, overrides in STUDIES[study]:
        scenario = (
            with_overrides(load_scenario("thermocline"), overrides)
            if overrides
            else load_scenario("thermocline")
        )
        method = make_method(method_name, scenario, None)
        runs = []
        for seed in range(seeds):
            result = run_inproc(scenario, method, seed)
            runs.append(run_metrics(result.records, scenario, method.uses_ranges, result.deliveries))
        for slave, e in aggregate(runs).items():
            print(
                f"| {label} | {slave} | {e['rmse_m']:.2f} | {e['channel_pcrlb_rmse_m']:.2f} | "
                f"{e['rmse_over_channel_bound']:.2f} | {e['nees_mean']:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main(sys.argv[1:])
