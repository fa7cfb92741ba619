"""Build hook for cenav's one compiled module; everything else is declared in pyproject.toml.

``agents.estimation._ekf`` (the EKF's range update on C doubles) is optional: where it cannot be built
(no C compiler), cenav runs the same arithmetic in Python and gives the same bits, more slowly.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "agents.estimation._ekf",
            sources=["agents/estimation/_ekf.c"],
            libraries=["m"],
            # no contraction of a·b + c into an FMA: the update's bits depend on which sums are fused
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
            optional=True,
        )
    ]
)
