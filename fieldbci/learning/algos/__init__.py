"""Training algorithms: a registry of trainers sharing one protocol.

    trainer = TRAINERS[name](env=env, demos=demos, config={...}, seed=0)
    trainer.train(total_env_steps, callback)   # callback(figures) once per iteration
    trainer.actor                               # an actor from fieldbci.learning.nets

`total_env_steps` counts environment transitions (E per `env.step`, each covering all N
followers). Figures passed to the callback include at least `env_steps` and
`normalized_reward` (mean imitation hit of the iteration); adversarial algorithms add
`disc_acc`, and every algorithm its losses.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Callable
from typing import Any, Protocol

from torch import nn

from fieldbci.learning.demos import Demos
from fieldbci.learning.env import FormationEnv

log = logging.getLogger(__name__)

Callback = Callable[[dict[str, float]], None]


class Trainer(Protocol):
    actor: nn.Module

    def __init__(self, *, env: FormationEnv, demos: Demos, config: dict[str, Any], seed: int) -> None: ...

    def train(self, total_env_steps: int, callback: Callback | None = None) -> None: ...


TRAINERS: dict[str, type[Any]] = {}


def register_trainer(name: str) -> Callable[[type[Any]], type[Any]]:
    """Class decorator: `@register_trainer("bc")` adds the class to `TRAINERS`."""

    def deco(cls: type[Any]) -> type[Any]:
        TRAINERS[name] = cls
        return cls

    return deco


# Each algorithm module registers itself on import; a module not written yet is skipped.
for _name in ("bc", "bci", "magail", "ilpo"):
    try:
        importlib.import_module(f"fieldbci.learning.algos.{_name}")
    except ModuleNotFoundError as _exc:
        if _exc.name != f"fieldbci.learning.algos.{_name}":
            raise
        log.debug("algorithm module %s not present", _name)
