"""The mission hash: content, not formatting; stable when the schema gains a defaulted field."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml

from fieldbci.mission.loader import load_mission, parse_mission

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("ckpt, mission", [
    ("bci_spiral5.pt", "spiral_5.yaml"), ("bci_spiral8.pt", "spiral_8.yaml"),
    ("bc_spiral5.pt", "spiral_5.yaml"), ("magail_spiral8.pt", "spiral_8.yaml"),
])
def test_shipped_checkpoints_still_match_their_mission(ckpt: str, mission: str) -> None:
    # The checkpoints were hashed before radio.extra_loss/burst/latency_s/jitter_s existed.
    blob = torch.load(REPO / "missions" / "policies" / ckpt, weights_only=True)
    header = json.loads(blob["header_json"])
    assert load_mission(REPO / "missions" / mission).sha256 == header["mission_sha256"]


def test_a_later_field_changes_the_hash_once_it_leaves_its_default() -> None:
    raw = yaml.safe_load((REPO / "missions" / "spiral_5.yaml").read_text())
    base = parse_mission(yaml.safe_dump(raw)).sha256
    explicit = dict(raw, radio={**raw.get("radio", {}), "extra_loss": 0.0, "latency_s": 0.0})
    assert parse_mission(yaml.safe_dump(explicit)).sha256 == base  # the default written out: same mission
    lossy = dict(raw, radio={**raw.get("radio", {}), "extra_loss": 0.3})
    bursty = dict(raw, radio={**raw.get("radio", {}), "burst": {}})
    hashes = {base, parse_mission(yaml.safe_dump(lossy)).sha256, parse_mission(yaml.safe_dump(bursty)).sha256}
    assert len(hashes) == 3
