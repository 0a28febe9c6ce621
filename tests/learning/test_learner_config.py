"""One config mechanism for every learner: unknown keys and wrong types are rejected with the
field path, for BC, bc_rnn, BCI, MAGAIL, ILPO and the nested TRPO config."""

from __future__ import annotations

import pytest

from fieldbci.errors import FieldbciError
from fieldbci.learning.algos.bc import BCConfig
from fieldbci.learning.algos.bci import BciConfig
from fieldbci.learning.algos.ilpo import IlpoConfig
from fieldbci.learning.algos.magail import MagailConfig
from fieldbci.learning.config import parse_config
from fieldbci.learning.trpo import TrpoConfig

CASES = [
    # (config class, overrides, text every error must contain)
    (BCConfig, {"lr": "fast"}, "lr: Input should be a valid number"),
    (BCConfig, {"batch_size": 3.5}, "batch_size: Input should be a valid integer"),
    (BCConfig, {"batch_size": True}, "batch_size: Input should be a valid integer"),
    (BCConfig, {"hidden": [64, 0]}, "hidden must list positive layer sizes"),
    (BCConfig, {"nope": 1}, "nope: unknown key (known: batch_size, belief_dim"),
    (BciConfig, {"zeta_fwd": 0.1}, "zeta_fwd: unknown key"),
    (BciConfig, {"k_steps": 0}, "k_steps must be >= 1"),
    (BciConfig, {"trpo": {"max_kll": 0.01}}, "trpo.max_kll: unknown key (known: accept_ratio"),
    (BciConfig, {"trpo": {"max_kl": "0.01"}}, "trpo.max_kl: Input should be a valid number"),
    (BciConfig, {"trpo": {"max_kl": 3.0}}, "trpo.max_kl: max_kl must be in (0, 1)"),
    (BciConfig, {"max_kl": 0.01}, "max_kl: unknown key"),  # TRPO fields are nested, not re-declared
    (MagailConfig, {"soft_labels": "yes"}, "soft_labels: Input should be a valid boolean"),
    (MagailConfig, {"reward_form": "log"}, "reward_form: Input should be 'neg_log_d' or 'logit'"),
    (MagailConfig, {"reward_sign": 0.5}, "reward_sign must be 1 or -1"),
    (MagailConfig, {"trpo": 0.01}, "trpo: Input should be a valid dictionary"),
    (IlpoConfig, {"remap": "fine"}, "remap: Input should be 'continuous' or 'primitives'"),
    (IlpoConfig, {"epsilon": 2.0}, "epsilon must be in [0, 1]"),
    (IlpoConfig, {"n_latent": "7"}, "n_latent: Input should be a valid integer"),
    (TrpoConfig, {"cg_iters": 0}, "cg_iters and vf_minibatch must be >= 1"),
]


@pytest.mark.parametrize(("cls", "overrides", "text"), CASES)
def test_bad_config_is_one_error_naming_the_field(cls: type, overrides: dict, text: str) -> None:
    with pytest.raises(FieldbciError) as ei:
        parse_config(cls, overrides, name="x config")
    assert ei.value.message == "x config: bad config"
    assert any(text in d for d in ei.value.details), ei.value.details


def test_good_config_is_frozen_nested_and_dumped() -> None:
    cfg = parse_config(BciConfig, {"trpo": {"max_kl": 0.02}, "zeta_mi": 0, "disc_lr": 1})
    assert cfg.trpo.max_kl == 0.02 and cfg.trpo.gamma == TrpoConfig().gamma
    assert cfg.zeta_mi == 0.0 and isinstance(cfg.zeta_mi, float)  # JSON's 0 for 0.0 is fine
    assert cfg.model_dump()["trpo"]["max_kl"] == 0.02
    with pytest.raises(Exception, match="frozen"):
        cfg.disc_lr = 3.0  # type: ignore[misc]
    assert parse_config(BCConfig, {"hidden": [32, 16]}).hidden == (32, 16)
    with pytest.raises(FieldbciError, match="must be a JSON object"):
        parse_config(BCConfig, [1, 2])  # type: ignore[arg-type]
