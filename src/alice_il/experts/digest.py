"""What an expert *is*, as a hash: results rows and caches are keyed by it, never by a card's id.

* exported (shipped zoo or a directory): the sha256 of the weights file, verified against the
  card when it was loaded, plus how the card says to run them (network, observation
  normalisation, head) — a copied card ``id`` cannot make other weights look the same;
* SB3 ``.zip``: the sha256 of the zip (and of its VecNormalize file, when one was named);
* scripted ``module:attr``: the spec plus the source of the module that defines it (already
  imported by ``load_expert``; a card alone never imports it) — editing the function in place
  changes the digest;
* any other object passed through the API: its class's source and its ``id``; ``None`` when
  neither can be read (such rows cannot be tied to their expert, and say so).
"""

from __future__ import annotations

import hashlib
import inspect
import sys
from typing import Any

from alice_il.utils import stable_hash


def expert_digest(expert: Any) -> str | None:
    """A 16-hex content hash of ``expert`` (see the module docstring), or None if unknowable."""
    card = getattr(expert, "card", None) or {}
    kind = card.get("kind")
    if kind == "exported" or "weights_sha256" in card:
        return stable_hash({k: card.get(k) for k in ("weights_sha256", "network", "obs_norm", "env_id")}, n=16)
    if kind == "sb3-zip":
        return stable_hash({"sha256": card.get("sha256"), "env_id": card.get("env_id")}, n=16)
    if kind == "scripted":
        spec = str(card.get("spec"))
        src = _module_source(spec.split(":")[0])
        return None if src is None else stable_hash({"spec": spec, "source": src}, n=16)
    try:
        src = inspect.getsource(type(expert))
    except (OSError, TypeError):
        return None
    return stable_hash({"class": type(expert).__qualname__, "source": src, "id": getattr(expert, "id", None)}, n=16)


def _module_source(name: str) -> str | None:
    """The sha256 of the source of module ``name`` if it is imported (loading a scripted expert
    imports it); a card naming a module never imports it."""
    mod = sys.modules.get(name)
    if mod is None:
        return None
    try:
        path = inspect.getsourcefile(mod)
        if path is None:
            return None
        with open(path, "rb") as f:
            return hashlib.sha256(f.read()).hexdigest()
    except (OSError, TypeError):
        return None
