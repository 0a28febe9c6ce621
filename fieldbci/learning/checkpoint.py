"""Policy checkpoints: `torch.save` of a JSON header, the actor's spec and its state dict.

The file holds only strings and tensors, so it is loaded with `weights_only=True` (no
pickle of arbitrary objects ever runs). Header fields: `algorithm`, `mission_sha256`,
`mission_name`, `obs_version`, `obs_layout`, `config`, `figures` (training), `command`,
`fieldbci_version`, `created_utc`; anything else the trainer adds is kept.
"""

from __future__ import annotations

import datetime as _dt
import json
import pickle
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch
from torch import nn

from fieldbci import __version__
from fieldbci.errors import FieldbciError
from fieldbci.learning.nets import build_actor
from fieldbci.learning.obs import DEFAULT_OBS_KIND, OBS_KINDS, OBS_VERSION, obs_dim, obs_layout

REQUIRED_HEADER = ("algorithm", "mission_sha256", "obs_version")


class CheckpointError(FieldbciError):
    """A checkpoint file that cannot be used."""


def save_checkpoint(path: str | Path, actor: nn.Module, header: dict[str, Any]) -> Path:
    """Write `actor` and `header` to `path`; the obs layout/version and package version are
    filled in when missing. Returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    kind = str(header.get("obs", DEFAULT_OBS_KIND))
    full = {
        "obs_version": OBS_VERSION,
        "obs": kind,
        "obs_layout": list(obs_layout(kind)),
        "fieldbci_version": __version__,
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        **header,
    }
    missing = [k for k in REQUIRED_HEADER if k not in full]
    if missing:
        raise ValueError(f"checkpoint header lacks {missing}")
    spec = actor.spec()  # type: ignore[operator]
    blob = {
        "header_json": json.dumps(full, default=_json_default),
        "actor_spec_json": json.dumps(spec),
        "state_dict": {k: v.detach().cpu() for k, v in actor.state_dict().items()},
    }
    tmp = p.with_name(p.name + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(p)
    return p


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, tuple | set):
        return list(obj)
    return str(obj)


_ZIP_MAGIC = b"PK\x03\x04"
_GLOBAL_RE = re.compile(r"GLOBAL ([\w.]+)")


def _torch_load(p: Path) -> Any:
    """torch.load(weights_only=True) with errors that say what is wrong with the file.

    PyTorch's own message for a file it will not unpickle suggests retrying with
    `weights_only=False`, which would run whatever code the file holds: never shown here."""
    with p.open("rb") as f:
        head = f.read(64)
    if not head:
        raise CheckpointError(f"checkpoint {p}: empty file, not a fieldbci checkpoint")
    if not head.startswith(_ZIP_MAGIC):
        if head[:1] == b"\x80":
            what = "a bare pickle (fieldbci checkpoints are torch.save zip archives, from `fieldbci train`)"
        elif all(32 <= c < 127 or c in (9, 10, 13) for c in head):
            what = "a text file"
        else:
            what = "not a torch.save archive"
        raise CheckpointError(f"checkpoint {p}: not a fieldbci checkpoint: {what}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch's pickle-protocol notes: the verdict below says it
            return torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = _GLOBAL_RE.search(str(exc))
        what = f"it holds a Python object ({found.group(1)})" if found else "it holds Python objects"
        raise CheckpointError(f"checkpoint {p}: not a fieldbci checkpoint: {what} that a checkpoint never "
                              "contains; not loaded, as unpickling it could run code") from None
    except (zipfile.BadZipFile, EOFError) as exc:
        raise CheckpointError(f"checkpoint {p}: truncated or damaged archive ({type(exc).__name__})") from None
    except Exception as exc:  # torch raises RuntimeError, KeyError, ... on a damaged archive
        first = str(exc).strip().splitlines()[0].split(". ")[0][:200] if str(exc).strip() else type(exc).__name__
        if "weights_only" in first:
            first = type(exc).__name__
        raise CheckpointError(f"checkpoint {p}: unreadable, truncated or damaged ({first})") from None


def load_checkpoint(
    path: str | Path, *, mission_sha256: str | None = None
) -> tuple[dict[str, Any], nn.Module]:
    """Read a checkpoint; returns (header, actor in eval mode).

    Every problem (missing, truncated, not a checkpoint, other observation version or
    dimensions, state that does not fit the spec, another mission when `mission_sha256`
    is given) is a `CheckpointError` naming the file.
    """
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"checkpoint {p}: not found")
    blob = _torch_load(p)
    if not isinstance(blob, dict) or not {"header_json", "actor_spec_json", "state_dict"} <= set(blob):
        raise CheckpointError(f"checkpoint {p}: not a fieldbci checkpoint (no header, spec and state)")
    try:
        header = json.loads(blob["header_json"])
        spec = json.loads(blob["actor_spec_json"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {p}: bad header ({exc})") from None
    if not isinstance(header, dict) or not isinstance(spec, dict):
        raise CheckpointError(f"checkpoint {p}: header and spec must be JSON objects")
    problems = [f"header lacks {k!r}" for k in REQUIRED_HEADER if k not in header]
    if "obs_version" in header and header["obs_version"] != OBS_VERSION:
        problems.append(f"observation version {header['obs_version']}, this fieldbci uses {OBS_VERSION}")
    # A header without `obs` predates the choice of layout: it is the engineered one.
    kind = header.get("obs", DEFAULT_OBS_KIND)
    if kind not in OBS_KINDS:
        problems.append(f"observation layout {kind!r}, this fieldbci knows {', '.join(OBS_KINDS)}")
    elif spec.get("obs_dim") != obs_dim(kind):
        problems.append(f"actor observation size {spec.get('obs_dim')}, expected {obs_dim(kind)} ({kind} layout)")
    elif "obs_layout" in header and list(header["obs_layout"]) != list(obs_layout(kind)):
        problems.append(f"observation layout {header['obs_layout']} differs from this fieldbci's {kind} layout")
    if spec.get("act_dim", 3) != 3:
        problems.append(f"actor action size {spec.get('act_dim')}, expected 3")
    if mission_sha256 is not None and header.get("mission_sha256") != mission_sha256:
        problems.append(
            f"trained on mission {header.get('mission_name', '?')} ({str(header.get('mission_sha256'))[:12]}),"
            f" not this one ({mission_sha256[:12]})"
        )
    if problems:
        raise CheckpointError(f"checkpoint {p}: cannot be used", details=problems)
    try:
        actor = build_actor(spec)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {p}: bad actor spec ({exc})") from None
    state = blob["state_dict"]
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {p}: state_dict is not a mapping")
    try:
        actor.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()][:6]
        raise CheckpointError(f"checkpoint {p}: weights do not fit the actor spec", details=lines) from None
    actor.eval()
    return header, actor
