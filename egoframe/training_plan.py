"""Which self-models the train stage trains, and in what order (read by the train stage, the
scenario's checks and the report; no stage module imports another):

* :func:`base_of` — the model a model builds on (its ``base`` setting), if any;
* :func:`training_order` — the keys to train, every base before the models that name it;
* :func:`trained_keys` — the keys a scenario's train stage trains, in the scenario's order.
"""

from __future__ import annotations

from typing import Any

from .errors import ConfigError


def base_of(spec) -> str | None:
    """The key of the model ``spec`` builds on (its ``base`` setting); None when it has none."""
    return getattr(spec.config, "base", None) if spec.config is not None else None


def training_order(models: dict[str, Any], only: tuple[str, ...] | None = None) -> list[str]:
    """Model keys with every base before the models that name it; checks the bases exist."""
    wanted = list(models) if only is None else list(only)
    for k in wanted:
        if k not in models:
            raise ConfigError(f"stages.train.models: '{k}' is not a key of models: (known: {', '.join(models)})")
    order: list[str] = []

    def visit(k: str, chain: tuple[str, ...]) -> None:
        if k in order:
            return
        if k in chain:
            raise ConfigError(f"models: base cycle {' → '.join(chain + (k,))}")
        b = base_of(models[k])
        if b is not None:
            if b not in models:
                raise ConfigError(f"models.{k}.base: '{b}' is not a key of models: (known: {', '.join(models)})")
            visit(b, chain + (k,))
        order.append(k)

    for k in wanted:
        visit(k, ())
    return order


def trained_keys(scenario) -> list[str]:
    """The model keys the train stage trains for ``scenario``, in the scenario's order:
    ``stages.train.models`` (every model when it is None) and every base they build on."""
    chosen = set(training_order(scenario.models, scenario.stages.train.models))
    return [k for k in scenario.models if k in chosen]
