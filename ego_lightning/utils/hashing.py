"""Stable digests: of a config subtree (the stage store's keys) and of a network's weights (the feature cache)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any

import torch


def config_hash(deciding: Mapping) -> str:
    """16 hex digits of the JSON of ``deciding`` (keys sorted)."""
    return hashlib.sha1(json.dumps(deciding, sort_keys=True, default=str).encode()).hexdigest()[:16]


def state_digest(state: Mapping[str, Any]) -> str:
    """sha1 of a ``state_dict``'s names, shapes, dtypes and bytes: the same weights give the same digest whichever
    file (a hand-network or a regressor checkpoint) they were read from."""
    h = hashlib.sha1()
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous()
        h.update(f"{name}|{tuple(t.shape)}|{t.dtype}".encode())
        h.update((t.view(torch.uint8) if t.dtype == torch.bfloat16 else t).numpy().tobytes())
    return h.hexdigest()


def strip_keys(obj: Any, ignored: frozenset[str]) -> Any:
    """``obj`` (plain containers) without the mapping keys in ``ignored``, at any depth; mappings sorted."""
    if isinstance(obj, Mapping):
        return {k: strip_keys(v, ignored) for k, v in sorted(obj.items()) if k not in ignored}
    if isinstance(obj, (list, tuple)):
        return [strip_keys(v, ignored) for v in obj]
    return obj
