"""Name → factory registries for slave filters and master planners.

A user's own filter or planner plugs in without editing cenav: register it from their package with
``@register_filter("name")`` / ``@register_planner("name")``, or name it in a scenario or on the command
line as ``"package.module:attribute"``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, TypeVar

from channel.common.errors import BadInput

F = TypeVar("F", bound=Callable[..., Any])

FILTERS: dict[str, Callable[..., Any]] = {}
PLANNERS: dict[str, Callable[..., Any]] = {}


def _register(table: dict[str, Callable[..., Any]], name: str) -> Callable[[F], F]:
    def decorate(factory: F) -> F:
        table[name] = factory
        return factory

    return decorate


def register_filter(name: str) -> Callable[[F], F]:
    """Register a slave filter factory ``factory(start_m, initial_covariance_m2) -> SlaveFilter``."""
    return _register(FILTERS, name)


def register_planner(name: str) -> Callable[[F], F]:
    """Register a master planner factory ``factory(**options) -> Planner``."""
    return _register(PLANNERS, name)


def _resolve(table: dict[str, Callable[..., Any]], name: str, what: str) -> Callable[..., Any]:
    if name in table:
        return table[name]
    if ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module_name), attr)  # type: ignore[no-any-return]
        except (ImportError, AttributeError) as exc:
            raise BadInput(f"{what} {name!r}: cannot import ({exc})") from None
    known = ", ".join(sorted(table))
    raise BadInput(f"{what} {name!r} is not known (known: {known}, or 'module:attribute')")


def resolve_filter(name: str) -> Callable[..., Any]:
    """Return the filter factory registered as ``name`` (or imported from ``module:attr``)."""
    import agents.estimation.filters  # noqa: F401  (registers the built-ins)

    return _resolve(FILTERS, name, "filter")


def resolve_planner(name: str) -> Callable[..., Any]:
    """Return the planner factory registered as ``name`` (or imported from ``module:attr``)."""
    import importlib.util

    import agents.planning.planners

    if importlib.util.find_spec("agents.planning.policy") is not None:
        import agents.planning.policy  # noqa: F401  (registers the trained-policy planner "ce")
    return _resolve(PLANNERS, name, "planner")
