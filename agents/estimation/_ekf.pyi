"""Types of the compiled EKF range update (``_ekf.c``)."""

def range_update(
    x: tuple[float, float],
    p: tuple[float, float, float, float],
    z_m: float,
    beacon: tuple[float, float],
    variance_m2: float,
) -> tuple[tuple[float, float], tuple[float, float, float, float]] | None: ...
