"""Which follower policy a trial flies: a name, a checkpoint path or a policy object, and
whether a checkpoint's trained envelope fits the mission (the CLI, the API and campaigns share it)."""

from __future__ import annotations

import logging
import os

from fieldbci.controllers.policies import EXPERT, EXPERT_TELEMETRY, ExpertPolicy, FollowerPolicy
from fieldbci.errors import FieldbciError
from fieldbci.mission.loader import Mission

log = logging.getLogger(__name__)

PolicyLike = str | os.PathLike[str] | FollowerPolicy | ExpertPolicy


def resolve_policy(policy: PolicyLike) -> FollowerPolicy | ExpertPolicy:
    """"expert", "expert-telemetry", a checkpoint path, or a policy object."""
    if isinstance(policy, ExpertPolicy):
        return policy
    if isinstance(policy, str | os.PathLike):
        name = os.fspath(policy)
        if name == "expert":
            return EXPERT
        if name == "expert-telemetry":
            return EXPERT_TELEMETRY
        from fieldbci.learning.policy import (
            load_policy,  # learning is heavy (torch): load on demand
        )

        return load_policy(name)
    if isinstance(policy, FollowerPolicy):
        return policy
    raise FieldbciError(f"policy: expected 'expert', a checkpoint path or a policy object, got {type(policy).__name__}")


def check_policy_fits(policy: object, mission: Mission, allow_other_mission: bool) -> None:
    header = getattr(policy, "header", None)
    if not isinstance(header, dict):
        return
    from fieldbci.learning.envelope import check_policy_for_mission
    # The checkpoint's trained envelope decides (fieldbci.learning.envelope): accept, warn, refuse.
    for warning in check_policy_for_mission(header, mission, allow_other_mission=allow_other_mission):
        log.warning("policy: %s", warning)
