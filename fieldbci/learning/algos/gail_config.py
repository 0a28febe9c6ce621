"""Configuration of the adversarial trainers (BCI, MAGAIL): `GailConfig`, TRPO nested.

A `fieldbci.learning.config.LearnerConfig`: unknown keys and wrong types are rejected with
their field path. The trainer is `gail_common.AdversarialTrainer`.
"""

from __future__ import annotations

from typing import Literal

from pydantic import model_validator

from fieldbci.learning.config import LearnerConfig
from fieldbci.learning.trpo import TrpoConfig

REWARD_FORMS = ("neg_log_d", "logit")


class GailConfig(LearnerConfig):
    """Fields shared by the adversarial trainers (BCI, MAGAIL); the TRPO step's own fields
    are nested under `trpo` (`{"trpo": {"max_kl": 0.02}}`)."""

    trpo: TrpoConfig = TrpoConfig()
    """The TRPO policy step and its value function (`fieldbci.learning.trpo.TrpoConfig`)."""

    rollout_steps: int = 0
    """Control steps per environment per iteration; 0 = the env's horizon (one episode)."""
    bptt_chunk: int = 25
    """Truncated-BPTT chunk (steps) when recomputing a recurrent actor; divides rollout_steps."""
    init_log_std: float = -1.0
    """Initial log-std of the Gaussian policy (log m/s); ~0.37 m/s."""
    disc_hidden: int = 64
    """Hidden units of each follower's discriminator (two tanh layers)."""
    disc_lr: float = 1e-3
    """Adam learning rate of the discriminators. 3e-4 with 5 steps (the earlier default) left
    the discriminators at chance even against an untrained policy 10 m off its slots
    (accuracy 0.44-0.54 over 6 iterations on tiny.yaml); 1e-3 with 10 steps reaches 0.84."""
    disc_steps: int = 10
    """Discriminator Adam steps per iteration (MAGAIL's code uses 1 on far bigger batches)."""
    disc_batch: int = 2048
    """Samples per follower and side in each discriminator step."""
    soft_labels: bool = True
    """Soft labels: agent ~ U(0.8, 1), expert ~ U(0, 0.2) (against overfitting)."""
    gp_weight: float = 0.0
    """Weight of the gradient penalty ``(||grad logit|| - 1)^2`` on expert/agent interpolates;
    0 disables it (the default). This one-centred (WGAN-GP) form asks the logit to change by
    about 1 per unit of normalised input, so expert and agent samples a fraction of a unit
    apart cannot get logits far apart: at weight 10 it held D near 0.5 on both sides."""
    value_hidden: int = 64
    """Hidden units of the (shared) value network."""
    bc_warmstart_steps: int = 500
    """Behaviour-cloning Adam steps on the demonstrations before adversarial training; 0 = off."""
    bc_lr: float = 1e-3
    """Learning rate of the BC warm start."""
    bc_batch: int = 32
    """Demonstration windows (recurrent) per BC step; x 64 samples for a feed-forward actor."""
    bc_window: int = 100
    """Window length (steps) of a recurrent BC sample."""
    reward_clip: float = 10.0
    """Rewards are clipped to [-reward_clip, reward_clip] (``-log D``: to [0, reward_clip])."""
    reward_form: Literal["neg_log_d", "logit"] = "neg_log_d"
    """``neg_log_d``: r = -log D (eq. 15, >= 0, saturates at 0 once D is sure a sample is the
    agent's); ``logit``: r = log(1 - D) - log D = -logit (does not saturate on either side)."""
    reward_sign: float = 1.0
    """+1: the policy ascends the discriminator's reward; -1 flips it (the control experiment
    of the adversarial-path test: the policy is then pushed AWAY from the expert)."""
    bc_reg_steps: int = 0
    """BC Adam steps on the demonstrations after every policy step (a GAIL+BC hybrid that
    anchors the policy to the expert while the discriminator is uninformative); 0 = off,
    the pure adversarial objective of the paper."""
    bc_reg_lr: float = 1e-4
    """Learning rate of those BC steps."""
    policy_warmup_iters: int = 1
    """First iterations train only the discriminators and the value function (no TRPO step),
    so that a warm-started policy is not pushed around by an untrained critic."""

    @model_validator(mode="after")
    def _check_gail(self) -> GailConfig:
        if self.rollout_steps < 0 or self.bptt_chunk < 1:
            raise ValueError("rollout_steps must be >= 0 and bptt_chunk >= 1")
        if self.reward_sign not in (1.0, -1.0):
            raise ValueError(f"reward_sign must be 1 or -1, got {self.reward_sign}")
        if self.disc_steps < 0 or self.disc_batch < 1 or self.disc_lr <= 0.0:
            raise ValueError("disc_steps must be >= 0, disc_batch >= 1, disc_lr > 0")
        return self
